//! Plain Python values to the core's [`core::Value`] tree and back: dicts,
//! lists and tuples, numbers, strings and booleans (numpy arrays and
//! scalars through `tolist()`). Nothing here knows a scenario key.

use delaytrack_core as core;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::errors::scenario_error;

/// How deep a document may nest ([`core::schema::MAX_DEPTH`], 16): the
/// conversion recurses once a level, so a deeper one (or a list that holds
/// itself) is refused, as a `ScenarioError` naming the key, before it can
/// exhaust the stack.
use core::schema::MAX_DEPTH;

/// A plain Python value as a [`core::Value`]; `path` (the dotted key so
/// far) names it in errors. `None` inside a table means "absent" and is
/// left out.
pub(crate) fn to_value(obj: &Bound<'_, PyAny>, path: &str) -> PyResult<core::Value> {
    to_value_at(obj, path, 0)
}

fn to_value_at(obj: &Bound<'_, PyAny>, path: &str, depth: usize) -> PyResult<core::Value> {
    let py = obj.py();
    let name = if path.is_empty() { "scenario" } else { path };
    if depth > MAX_DEPTH {
        return Err(scenario_error(py, name, &format!("nests more than {MAX_DEPTH} levels deep")));
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(core::Value::Bool(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        return obj
            .extract::<i64>()
            .map(core::Value::Int)
            .map_err(|_| scenario_error(py, name, &format!("{obj} does not fit a 64-bit integer")));
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(core::Value::Float(obj.extract()?));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(core::Value::Str(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut entries = Vec::with_capacity(d.len());
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| scenario_error(py, name, &format!("has a key {k} that is not a string")))?;
            if v.is_none() {
                continue;
            }
            // A document is named down to `section.key`; what nests inside a
            // key's value is named by that key.
            let dotted = match depth {
                0 => key.clone(),
                1 => format!("{path}.{key}"),
                _ => path.to_string(),
            };
            entries.push((key, to_value_at(&v, &dotted, depth + 1)?));
        }
        return Ok(core::Value::Table(entries));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = obj.try_iter()?.collect::<PyResult<_>>()?;
        return items.iter().map(|v| to_value_at(v, path, depth + 1)).collect::<PyResult<Vec<_>>>().map(core::Value::List);
    }
    // numpy arrays and scalars (and anything else that lists itself).
    if obj.hasattr("tolist")? {
        let plain = obj.call_method0("tolist")?;
        if !plain.is(obj) {
            return to_value_at(&plain, path, depth + 1);
        }
    }
    let type_name = obj.get_type().name()?;
    Err(scenario_error(py, name, &format!("must be a number, a string, a boolean, a list or a table, not {type_name} {}", obj.repr()?)))
}

/// A [`core::Value`] as plain Python: tables as dicts, lists as lists.
pub(crate) fn to_python<'py>(py: Python<'py>, value: &core::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match value {
        core::Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        core::Value::Int(i) => i.into_pyobject(py)?.into_any(),
        core::Value::Float(x) => PyFloat::new(py, *x).into_any(),
        core::Value::Str(s) => PyString::new(py, s).into_any(),
        core::Value::List(items) => PyList::new(py, items.iter().map(|v| to_python(py, v)).collect::<PyResult<Vec<_>>>()?)?.into_any(),
        core::Value::Table(entries) => {
            let d = PyDict::new(py);
            for (k, v) in entries {
                d.set_item(k, to_python(py, v)?)?;
            }
            d.into_any()
        }
    })
}

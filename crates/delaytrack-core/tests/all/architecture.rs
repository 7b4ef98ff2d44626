//! The core's module graph: read from the sources, it must be acyclic and
//! every import must go down the layers of [`LAYERS`] (docs/architecture.md
//! gives the same table and says what each layer is).
//!
//! A module is a top-level file of `src/` (`src/x.rs`, with `src/x/**` as
//! part of `x`). Its imports are the crate paths its code names:
//! `use crate::x…`, `crate::x::…` anywhere in an expression or type,
//! `crate::{x, y::…}`, and `crate::Name` for a name `lib.rs` re-exports
//! from `x`. `super::` names the enclosing module, which is always the same
//! top-level module (a test module's parent, or `sim` for `sim/lanes`), so
//! it adds no edge. Comments (doc links included) and string literals are
//! not code and are skipped: a link in the docs does not make a dependency.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers, lowest first. A module may import only modules of lower
/// layers.
const LAYERS: &[(&str, &[&str])] = &[
    // CPU feature probe, elementary functions, interpolating splines, the error types.
    ("foundation", &["cpu", "error", "fastmath", "spline"]),
    // The unicycle and its frames: (1), (3)-(5); the rules a configuration value meets.
    ("model", &["model", "rules"]),
    // The parts of a loop: path (35), history, measurement, plant and its delay over time, predictors (10)-(12).
    ("parts", &["delay_profile", "history", "measurement", "plant", "predictor", "reference"]),
    // The tracking law (34), (36)-(37), the baseline predictors, Theorem 1 and Corollary 1.
    ("laws and bounds", &["baselines", "control", "stability"]),
    // The two ways of closing the loop: the continuous simulator and the discrete tracker.
    ("loops", &["sim", "tracker"]),
    // A recorded run.
    ("records", &["trajectory"]),
    // The tracker driving the plant through a zero-order hold.
    ("sampled run", &["sampled"]),
    // Every scenario key: its type, default, unit and rule, and a document checked by them.
    ("schema", &["schema"]),
    // A scenario file's values, validated; builds every loop above from them.
    ("scenario", &["scenario"]),
    // Robots following one another, each run on the continuous loop.
    ("platoon", &["platoon"]),
    // Many scenarios, summarised.
    ("batch", &["batch"]),
];

type Graph = BTreeMap<String, BTreeSet<String>>;

/// Blanks comments and the contents of string and character literals,
/// keeping line breaks and lifetimes.
fn strip(src: &str) -> String {
    let c: Vec<char> = src.chars().collect();
    let ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < c.len() {
        let next = c.get(i + 1).copied();
        if c[i] == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if c[i] == '/' && next == Some('*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if c[i] == '\n' {
                        out.push('\n');
                    }
                    i += 1;
                }
            }
            out.push(' ');
        } else if c[i] == 'r' && (i == 0 || !ident(c[i - 1]) || c[i - 1] == 'b') && matches!(next, Some('"') | Some('#')) {
            // A raw string r"…" or r#"…"#, if the hashes end in a quote.
            let mut j = i + 1;
            while j < c.len() && c[j] == '#' {
                j += 1;
            }
            if c.get(j) != Some(&'"') {
                out.push(c[i]);
                i += 1;
                continue;
            }
            let hashes = j - i - 1;
            j += 1;
            loop {
                if j >= c.len() {
                    break;
                }
                if c[j] == '"' && (0..hashes).all(|k| c.get(j + 1 + k) == Some(&'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            out.push_str("\"\"");
            i = j;
        } else if c[i] == '"' {
            i += 1;
            while i < c.len() && c[i] != '"' {
                i += if c[i] == '\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if c[i] == '\'' && next == Some('\\') {
            // An escaped character literal: '\n', '\'', '\u{..}'.
            i += 2;
            while i < c.len() && c[i] != '\'' {
                i += 1;
            }
            i += 1;
            out.push_str("' '");
        } else if c[i] == '\'' && c.get(i + 2) == Some(&'\'') {
            i += 3;
            out.push_str("' '");
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

fn is_ident(ch: char) -> bool {
    ch.is_alphanumeric() || ch == '_'
}

/// The leading identifier of `s` (after whitespace).
fn leading_ident(s: &str) -> &str {
    let s = s.trim_start();
    let end = s.find(|ch: char| !is_ident(ch)).unwrap_or(s.len());
    &s[..end]
}

/// The items of a brace group `{a, b::{c, d}, e as f}` that starts at
/// `s[0] == '{'`, split at its top-level commas.
fn brace_items(s: &str) -> Vec<&str> {
    let mut depth = 0;
    let mut items = Vec::new();
    let mut start = 1;
    for (i, ch) in s.char_indices() {
        match ch {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    items.push(&s[start..i]);
                    break;
                }
            }
            ',' if depth == 1 => {
                items.push(&s[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    items.into_iter().map(str::trim).filter(|x| !x.is_empty()).collect()
}

/// The first path segments after every `crate::` in (stripped) code.
fn crate_paths(code: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut from = 0;
    while let Some(at) = code[from..].find("crate") {
        let i = from + at;
        from = i + 5;
        let before = code[..i].chars().next_back();
        let after = code[i + 5..].chars().next();
        if before.is_some_and(is_ident) || after.is_some_and(is_ident) {
            continue;
        }
        let rest = code[i + 5..].trim_start();
        let Some(rest) = rest.strip_prefix("::") else { continue };
        let rest = rest.trim_start();
        if rest.starts_with('{') {
            for item in brace_items(rest) {
                let first = leading_ident(item);
                if !first.is_empty() && first != "self" {
                    found.push(first.to_string());
                }
            }
        } else {
            let first = leading_ident(rest);
            if !first.is_empty() {
                found.push(first.to_string());
            }
        }
    }
    found
}

/// `lib.rs`: its modules and, for each name it re-exports, the module the
/// name comes from.
fn root(lib: &str) -> (BTreeSet<String>, BTreeMap<String, String>) {
    let code = strip(lib);
    let mut modules = BTreeSet::new();
    let mut reexports = BTreeMap::new();
    for stmt in code.split(';') {
        let words: Vec<&str> = stmt.split_whitespace().collect();
        let Some(kw) = words.iter().position(|w| *w == "mod" || *w == "use") else { continue };
        let rest = words[kw + 1..].join(" ");
        if words[kw] == "mod" {
            modules.insert(leading_ident(&rest).to_string());
            continue;
        }
        let rest = rest.strip_prefix("crate::").unwrap_or(&rest);
        let module = leading_ident(rest).to_string();
        let tail = rest[module.len()..].trim_start().trim_start_matches("::").trim_start();
        let items = if tail.starts_with('{') { brace_items(tail) } else { vec![tail] };
        for item in items {
            // `a::b::Name`, `Name as Alias`: the name seen at the root.
            let name = item.rsplit(" as ").next().unwrap_or(item);
            let name = name.rsplit("::").next().unwrap_or(name).trim();
            if !name.is_empty() && name != "*" {
                reexports.insert(name.to_string(), module.clone());
            }
        }
    }
    (modules, reexports)
}

/// The graph of the sources `files` (module name, code), resolving
/// `crate::Name` through `lib`'s re-exports. Errors: paths that name no
/// module.
fn graph(lib: &str, files: &[(String, String)]) -> Result<Graph, Vec<String>> {
    let (modules, reexports) = root(lib);
    let mut g = Graph::new();
    let mut unresolved = Vec::new();
    for (module, src) in files {
        let edges = g.entry(module.clone()).or_default();
        for first in crate_paths(&strip(src)) {
            let target = if modules.contains(&first) {
                first
            } else if let Some(m) = reexports.get(&first) {
                m.clone()
            } else {
                unresolved.push(format!("{module}: crate::{first} names no module and no re-export of lib.rs"));
                continue;
            };
            if target != *module {
                edges.insert(target);
            }
        }
    }
    if unresolved.is_empty() {
        Ok(g)
    } else {
        Err(unresolved)
    }
}

/// A cycle of `g`, as the path `a -> b -> … -> a`, if there is one.
fn find_cycle(g: &Graph) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done,
    }
    fn visit(g: &Graph, node: &str, marks: &mut BTreeMap<String, Mark>, stack: &mut Vec<String>) -> Option<Vec<String>> {
        marks.insert(node.to_string(), Mark::Open);
        stack.push(node.to_string());
        for next in g.get(node).into_iter().flatten() {
            match marks.get(next.as_str()).copied().unwrap_or(Mark::New) {
                Mark::Open => {
                    let from = stack.iter().position(|n| n == next).expect("open nodes are on the stack");
                    let mut cycle = stack[from..].to_vec();
                    cycle.push(next.clone());
                    return Some(cycle);
                }
                Mark::New => {
                    if let Some(c) = visit(g, next, marks, stack) {
                        return Some(c);
                    }
                }
                Mark::Done => {}
            }
        }
        stack.pop();
        marks.insert(node.to_string(), Mark::Done);
        None
    }
    let mut marks = BTreeMap::new();
    for node in g.keys() {
        if marks.get(node.as_str()).copied().unwrap_or(Mark::New) == Mark::New {
            if let Some(c) = visit(g, node, &mut marks, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

/// The edges of `g` that do not go down [`LAYERS`], and the modules the
/// table does not place (or places but that do not exist).
fn layer_violations(g: &Graph) -> Vec<String> {
    let layer: BTreeMap<&str, usize> = LAYERS.iter().enumerate().flat_map(|(i, (_, ms))| ms.iter().map(move |m| (*m, i))).collect();
    let mut bad = Vec::new();
    for m in g.keys() {
        if !layer.contains_key(m.as_str()) {
            bad.push(format!("module {m} has no layer: place it in LAYERS (and in docs/architecture.md)"));
        }
    }
    for m in layer.keys() {
        if !g.contains_key(*m) {
            bad.push(format!("LAYERS names {m}, which is not a module of src/"));
        }
    }
    for (from, tos) in g {
        for to in tos {
            if let (Some(&a), Some(&b)) = (layer.get(from.as_str()), layer.get(to.as_str())) {
                if b >= a {
                    bad.push(format!("{from} ({}) imports {to} ({}): only lower layers may be imported", LAYERS[a].0, LAYERS[b].0));
                }
            }
        }
    }
    bad
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The core's `lib.rs` and its other sources by top-level module.
fn core_sources() -> (String, Vec<(String, String)>) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut paths = Vec::new();
    rust_files(&src, &mut paths);
    paths.sort();
    let mut lib = None;
    let mut files = Vec::new();
    for path in paths {
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let rel = path.strip_prefix(&src).expect("under src");
        let first = rel.components().next().expect("a file").as_os_str().to_str().expect("a UTF-8 name");
        if first == "lib.rs" {
            lib = Some(text);
        } else {
            files.push((first.trim_end_matches(".rs").to_string(), text));
        }
    }
    (lib.expect("src/lib.rs"), files)
}

fn core_graph() -> Graph {
    let (lib, files) = core_sources();
    graph(&lib, &files).unwrap_or_else(|e| panic!("unresolved crate paths:\n{}", e.join("\n")))
}

#[test]
fn the_core_has_no_import_cycle() {
    let g = core_graph();
    if let Some(cycle) = find_cycle(&g) {
        panic!("import cycle: {}", cycle.join(" -> "));
    }
}

#[test]
fn every_import_goes_down_the_layers() {
    let bad = layer_violations(&core_graph());
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn the_graph_sees_the_imports_the_layers_are_about() {
    // Edges the code has today, one per way of naming a module: if the
    // reader stopped seeing them, the two tests above would pass vacuously.
    let g = core_graph();
    for (from, to) in
        [("scenario", "tracker"), ("tracker", "reference"), ("sampled", "tracker"), ("batch", "scenario"), ("model", "fastmath")]
    {
        assert!(g[from].contains(to), "{from} -> {to} not seen; {from} imports {:?}", g[from]);
    }
    assert!(g.len() >= 18, "{} modules: {:?}", g.len(), g.keys());
}

/// A small crate: `lib.rs` and its files.
fn toy(files: &[(&str, &str)]) -> Result<Graph, Vec<String>> {
    let lib = "pub mod a;\npub mod b;\npub mod c;\npub use c::{Thing, Other as Renamed};\n";
    graph(lib, &files.iter().map(|(m, s)| (m.to_string(), s.to_string())).collect::<Vec<_>>())
}

#[test]
fn every_way_of_naming_a_module_is_an_edge_and_comments_are_not() {
    let g = toy(&[
        ("a", "use crate::{b::X, c};\nfn f() -> crate :: b::Y { todo!() }\nmod tests { use super::*; }"),
        ("b", "// use crate::a;\n/// [`crate::a::f`]\n/* crate::a */ const S: &str = \"crate::a::f\"; const R: &str = r#\"crate::a\"#;\nfn g<'x>(c: char) -> bool { c == '\"' }"),
        ("c", "fn h() { let _ = crate::Renamed::new(); }"),
    ])
    .unwrap();
    assert_eq!(g["a"], ["b", "c"].iter().map(|s| s.to_string()).collect());
    assert!(g["b"].is_empty(), "{:?}", g["b"]);
    // A re-export of c's own is c itself: no edge.
    assert!(g["c"].is_empty(), "{:?}", g["c"]);
    let g = toy(&[("a", "fn h() { crate::Thing::new(); }"), ("b", ""), ("c", "")]).unwrap();
    assert!(g["a"].contains("c"));
    assert!(toy(&[("a", "use crate::nowhere::X;")]).is_err());
}

#[test]
fn a_cycle_is_found_and_reported_as_a_path() {
    // The cycle the core had: scenario -> sampled -> tracker -> scenario.
    let lib = "pub mod scenario;\npub mod sampled;\npub mod tracker;\npub mod reference;\n";
    let files = [
        ("reference", ""),
        ("scenario", "use crate::sampled::simulate_sampled;\nuse crate::reference::Lemniscate;"),
        ("sampled", "use crate::tracker::{Tracker, TrackerConfig};"),
        ("tracker", "use crate::scenario::{PredictorKind, ReferenceSpec, Scenario};"),
    ];
    let files: Vec<(String, String)> = files.iter().map(|(m, s)| (m.to_string(), s.to_string())).collect();
    let g = graph(lib, &files).unwrap();
    let cycle = find_cycle(&g).expect("a cycle");
    assert_eq!(cycle.first(), cycle.last());
    let mut members: Vec<&str> = cycle[1..].iter().map(String::as_str).collect();
    members.sort();
    assert_eq!(members, ["sampled", "scenario", "tracker"], "{cycle:?}");
    // The same graph breaks the layers: tracker (loops) imports scenario.
    assert!(layer_violations(&g).iter().any(|v| v.starts_with("tracker (loops) imports scenario")));
    // Without the back edge there is none.
    let mut g = g;
    g.get_mut("tracker").unwrap().clear();
    assert_eq!(find_cycle(&g), None);
}

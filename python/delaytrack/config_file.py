"""``delaytrack node --config node.toml``: every node option from a file,
under the flags' own names (``rate = 100``, ``inject-delay = 0.12`` or
``inject_delay``, ``stamped = true``); a flag on the command line overrides
the file. A relative path in the file (``scenario``, ``reference``,
``log``) is relative to the file's folder. The file is read as every input file is (size, encoding, not a
FIFO: :mod:`delaytrack.textfile`), and each value goes through its flag's
own check, so a bad one is refused as the flag would be, naming the key."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from delaytrack.textfile import read_toml


class ConfigFileError(ValueError):
    """A configuration file that cannot be the options it names (the message says which key and why)."""


def apply(parser: argparse.ArgumentParser, path: Path) -> None:
    """Makes the options ``path`` names the defaults of ``parser``'s flags
    (a required flag the file gives is then not required).

    Raises
    ------
    ConfigFileError
        An unknown key, a section, a value of the wrong kind, or one its
        flag refuses.
    InputFileError
        The file cannot be read as TOML (:func:`delaytrack.textfile.read_toml`).
    """
    document = read_toml(path, "node configuration")
    actions = {s: a for a in parser._actions for s in a.option_strings if s.startswith("--")}
    for key, value in document.items():
        option = "--" + str(key).replace("_", "-")
        action = actions.get(option)
        if action is None or option in ("--config", "--help"):
            known = ", ".join(sorted(s[2:] for s in actions if s not in ("--config", "--help")))
            raise ConfigFileError(f"{path}: {key!r} is not an option of this command (its flags' names: {known})")
        action.default = _value(path, key, action, value)
        action.required = False


def _value(path: Path, key: str, action: argparse.Action, value: Any) -> Any:
    where = f"{path}: {key}"
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        if not isinstance(value, bool):
            raise ConfigFileError(f"{where} must be true or false, not {value!r}")
        return value if isinstance(action, argparse._StoreTrueAction) else not value
    if isinstance(value, (dict, list, bool)) or value is None:
        raise ConfigFileError(f"{where} must be a number or a string, not {type(value).__name__}")
    text = str(value)
    try:
        converted = action.type(text) if callable(action.type) else text
    except (argparse.ArgumentTypeError, TypeError, ValueError) as e:
        raise ConfigFileError(f"{where}: {e}") from None
    if isinstance(converted, Path) and not converted.is_absolute():
        converted = path.parent / converted  # a file named in the file is found beside it
    if action.choices is not None and converted not in action.choices:
        raise ConfigFileError(f"{where} must be one of {', '.join(map(str, action.choices))}, not {value!r}")
    return converted

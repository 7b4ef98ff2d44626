"""The one reader of the text files delaytrack takes: scenario files, sweep
specs, the node's reference files (TOML or CSV).

A file is checked before it is parsed: at most :data:`MAX_BYTES` bytes (:data:`MAX_CSV_BYTES` for a CSV)
(larger is refused unread), UTF-8 (a leading byte-order mark is accepted
and dropped), and for TOML at most :data:`MAX_DEPTH` levels of nesting,
counted on the text (table headers, dotted keys, arrays and inline tables
together), so that neither a deeply nested array (Python's ``tomllib``
recurses once per level) nor a key of thousands of dotted parts (whose
tables it builds in time quadratic in their number) ever reaches the parser.

Every refusal is one :class:`InputFileError`, a :class:`ScenarioError`
whose ``key`` is the file's name and whose message is one line,
``PATH: problem``; the command line prints it and exits with status 2.
"""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path
from typing import Any

from delaytrack._core import ScenarioError

MAX_BYTES = 1_000_000
"""The largest TOML file read, bytes (1 MB; the scenarios in scenarios/ are 0.7 to 1.8 kB,
``wc -c scenarios/*.toml``)."""

MAX_CSV_BYTES = 16_000_000
"""The largest CSV reference file read, bytes (16 MB: some 500,000 rows of
``t, x, y``, over an hour of samples at 100 Hz)."""

MAX_DEPTH = 16
"""The deepest nesting a TOML file may have: a value inside ``[a.b]`` under
the key ``c.d`` in an array of arrays is 6 levels deep."""


class InputFileError(ScenarioError):
    """An input file was refused before or while it was parsed: missing, not
    a file, too large, not UTF-8, nested too deep, or not valid TOML.

    ``str(e)`` is ``"PATH: problem"`` (one line); ``e.key`` is ``PATH``,
    ``e.problem`` the rest, ``e.path`` the :class:`~pathlib.Path`.
    """

    key: str
    problem: str
    path: Path

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        problem = " ".join(problem.split())  # one line, whatever a parser said
        super().__init__(f"{os.fspath(path)}: {problem}")
        self.key = os.fspath(path)
        self.problem = problem
        self.path = Path(path)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.key, self.problem))


def read_text(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_BYTES) -> str:
    """The text of the file ``path`` (``what`` it is, e.g. ``"scenario
    file"``, for the messages), a leading UTF-8 byte-order mark dropped.

    At most ``max_bytes + 1`` bytes are ever read: a larger file (or an
    endless one, such as a device) is refused by its size.

    Raises
    ------
    InputFileError
        The file is missing, a directory, unreadable, over ``max_bytes``
        bytes, or not UTF-8.
    """
    p = Path(path)
    try:
        with p.open("rb") as f:
            data = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise InputFileError(p, "no such file") from None
    except IsADirectoryError:
        raise InputFileError(p, f"is a directory, not a {what}") from None
    except OSError as e:
        raise InputFileError(p, f"cannot read: {e.strerror or e}") from None
    except ValueError:  # the name holds a NUL byte
        raise InputFileError(p, "cannot read: the name holds a NUL byte") from None
    if len(data) > max_bytes:
        raise InputFileError(p, f"larger than {_size(max_bytes)}, the limit for a {what}; refused unread")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputFileError(p, f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}); a {what} is UTF-8") from None


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """The TOML file ``path`` as plain values (:func:`read_text`'s checks,
    then :func:`parse_toml`'s).

    Raises
    ------
    InputFileError
        As :func:`read_text` and :func:`parse_toml` say.
    """
    return parse_toml(read_text(path, what), path, what)


def parse_toml(text: str, name: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """``text`` (the TOML of ``name``, a ``what``) as plain values, after
    :func:`check_depth`.

    Raises
    ------
    InputFileError
        Nested deeper than :data:`MAX_DEPTH`, or not valid TOML (the message
        gives the parser's line and column).
    """
    check_depth(text, name, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputFileError(name, f"not valid TOML: {e}") from None
    except RecursionError:  # the depth check should have stopped it first
        raise InputFileError(name, f"nested too deep to parse; a {what} nests at most {MAX_DEPTH} levels") from None
    except ValueError as e:  # an integer of more than 4300 digits
        raise InputFileError(name, f"not valid TOML: {str(e).split(';')[0]}") from None


# TOML's tokens as far as nesting goes: string openers (strings' brackets and
# dots do not count), whole one-line strings, comments, the structural
# characters, runs of anything else. Possessive quantifiers: no backtracking.
_TOKEN = re.compile(r'"""|\'\'\'|"(?:[^"\\\n]++|\\.)*+"|\'[^\'\n]*+\'|["\']|#[^\n]*+|[\[\]{}=,.\n]|[ \t\r]++|[^\[\]{}=,.\n \t\r"\'#]++')
# What a value may hold between the characters that matter to the count, by
# the container it is in: a run of numbers, commas, dots is one token.
_VALUE_RUN = {
    "": re.compile(r"[^\[\]{}\"'#\n]++"),  # at the top: the line ends the statement
    "[": re.compile(r"[^\[\]{}\"'#]++"),  # in an array: commas change nothing
    "{": re.compile(r"[^\[\]{}\"'#,\n]++"),  # in an inline table: a comma starts a key
}


def _string_end(text: str, start: int, quote: str) -> int:
    """The end of the multi-line string whose body starts at ``start``
    (after its three ``quote``), or -1 when it is never closed."""
    i = start
    while True:
        j = text.find(quote * 3, i)
        if j < 0:
            return -1
        k = j
        while quote == '"' and k > start and text[k - 1] == "\\":
            k -= 1
        if (j - k) % 2 == 0:  # not an escaped quote
            break
        i = j + 1
    end = j + 3
    while end < len(text) and end < j + 5 and text[end] == quote:  # up to two quotes of the body
        end += 1
    return end


def check_depth(text: str, name: str | os.PathLike[str], what: str, limit: int = MAX_DEPTH) -> None:
    """Refuses TOML ``text`` nested more than ``limit`` levels deep, without
    parsing it: a key's dotted parts (and a table header's) are one level
    each, an array or inline table one more, a ``[[header]]``'s array one.

    One pass, stopping at the first level too deep (or at a string never
    closed, where the parser stops too): linear in the text's length. For
    invalid TOML it is only a bound; the parser then says what is wrong.

    Raises
    ------
    InputFileError
        Deeper than ``limit``; the message gives the line.
    """
    levels: list[int] = []  # the depth of each open array or inline table, outside it
    kinds: list[str] = []  # its bracket
    base = 0  # the depth of the current [table] header
    depth = 0  # the depth of the current container
    parts = 0  # dotted parts of the key being read (or of the value's key)
    key_mode = True  # reading a key (else a value)
    header = 0  # 1: inside [header], 2: inside [[header]], 3: its first ] read
    line = 1
    last = ""  # the previous structural token
    pos, n = 0, len(text)

    def refuse() -> None:
        raise InputFileError(name, f"nested more than {limit} levels deep at line {line}, the limit for a {what}; refused before parsing")

    while pos < n:
        if not key_mode and not header:
            run = _VALUE_RUN[kinds[-1] if kinds else ""].match(text, pos)
            if run:
                line += text.count("\n", pos, run.end())
                pos = run.end()
                continue
        m = _TOKEN.match(text, pos)
        tok = m.group() if m else text[pos]  # (the alternatives match any character)
        pos += len(tok)
        c = tok[0]
        if tok in ('"""', "'''"):
            end = _string_end(text, pos, c)
            if end < 0:
                return
            line += text.count("\n", pos, end)
            pos = end
        elif tok in ('"', "'"):
            return  # a string never closed on its line: the parser stops here
        if c == "\n":
            line += 1
            if not kinds:  # a statement ends at the end of its line
                key_mode, parts, header, depth = True, 0, 0, base
            continue
        if c in " \t\r#":
            continue
        if header:
            if c == "[" and last == "[" and header == 1 and parts == 0:
                header = 2
            elif c == "]" and header == 2:
                header = 3
            elif c == "]":
                base = depth = parts + (header == 3)
                header = 0
                if base > limit:
                    refuse()
            elif c == ".":
                parts += 1
                if parts > limit:
                    refuse()
            elif parts == 0:
                parts = 1
            last = c
            continue
        if key_mode:
            if c == "[" and not kinds and parts == 0:
                header = 1
            elif c == "=":
                key_mode = False
            elif c == "}" and kinds and kinds[-1] == "{":  # {} or a trailing comma
                kinds.pop()
                depth = levels.pop()
                key_mode, parts = False, 0
            elif c == "." or parts == 0:
                parts += 1
                if depth + parts > limit:
                    refuse()
            last = c
            continue
        # a value
        if c in "[{":
            inner = depth + max(parts, 1)
            if inner + 1 > limit:
                refuse()
            levels.append(depth)
            kinds.append(c)
            depth, parts, key_mode = inner, 0, c == "{"
        elif c in "]}" and kinds:
            kinds.pop()
            depth = levels.pop()
            parts = 0
        elif c == "," and kinds:
            parts = 0
            key_mode = kinds[-1] == "{"
        last = c


def _size(n: int) -> str:
    return f"{n / 1e6:g} MB ({n:,} bytes)"

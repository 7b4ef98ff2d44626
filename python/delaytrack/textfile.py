"""The one reader of the text files delaytrack takes: scenario files, sweep
specs, the node's reference files (TOML or CSV).

A file is checked before it is opened: it must be a regular file (a FIFO,
a device or a socket is refused by its ``stat``, so a command never waits on
one; the file is then opened non-blocking and its descriptor checked again,
so a file swapped for a FIFO in between is refused too: :func:`open_regular`,
which every reader of an input file uses). Then before it is parsed: at most
:data:`MAX_BYTES` bytes (:data:`MAX_CSV_BYTES` for a CSV)
(larger is refused unread), UTF-8 (a leading byte-order mark is accepted
and dropped), and for TOML at most :data:`MAX_DEPTH` levels of nesting,
counted on the text (table headers, dotted keys, arrays and inline tables
together), so that neither a deeply nested array (Python's ``tomllib``
recurses once per level) nor a key of thousands of dotted parts (whose
tables it builds in time quadratic in their number) ever reaches the parser.

Every refusal is one :class:`InputFileError`, a :class:`ScenarioError`
whose ``key`` is the file's name and whose message is one line,
``PATH: problem``; the command line prints it and exits with status 2. A
message that quotes the file's content quotes at most :data:`QUOTE_CHARS`
characters of it (:func:`quote`), never a whole line.
"""

from __future__ import annotations

import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any, BinaryIO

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


QUOTE_CHARS = 40
"""The most characters of a file's content an error message quotes."""


def quote(text: object, limit: int = QUOTE_CHARS) -> str:
    """``text`` (a ``str``, else its ``repr``) in double quotes for one line
    of an error message: control and other unprintable characters escaped
    (``\\n``, ``\\x00``, ``\\ufeff``), at most ``limit`` characters between the
    quotes, the last an ellipsis (``…``) where it was cut."""
    raw = text if isinstance(text, str) else repr(text)
    pieces = [_escape(c) for c in raw[: limit + 1]]  # more is never shown
    if sum(map(len, pieces)) <= limit and len(raw) <= limit:
        return '"' + "".join(pieces) + '"'
    out, used = [], 0
    for piece in pieces:
        if used + len(piece) > limit - 1:
            break
        out.append(piece)
        used += len(piece)
    return '"' + "".join(out) + '\u2026"'


def _escape(c: str) -> str:
    if c in '"\\':
        return "\\" + c
    return c if c.isprintable() else repr(c)[1:-1]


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


_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(mode: int, what: str) -> str | None:
    """Why a file of ``mode`` cannot be a ``what``, or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return f"is a directory, not a {what}"
    kind = next((name for test, name in _KINDS if test(mode)), "not a file")
    return f"is {kind}, not a regular file; a {what} must be one"


def open_regular(path: str | os.PathLike[str], what: str) -> BinaryIO:
    """The regular file ``path`` (a ``what``, for the messages), opened for
    reading in binary.

    The name is checked with ``os.stat`` before it is opened: a FIFO, a
    device or a socket is refused without opening it (opening a FIFO waits
    for a writer; reading a device may never end). The file is then opened
    with ``O_NONBLOCK`` (so even a FIFO swapped in after the check does not
    wait) and its descriptor checked again with ``os.fstat``, which closes
    that race: what is read is the regular file that was checked.

    Raises
    ------
    InputFileError
        Missing, a directory, not a regular file, or unreadable.
    """
    p = Path(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    reason = None
    try:
        reason = _not_regular(os.stat(p).st_mode, what)
        if reason is None:
            fd = os.open(p, flags)
    except FileNotFoundError:
        raise InputFileError(p, "no such file") from None
    except OSError as e:
        raise InputFileError(p, f"cannot read: {e.strerror or e}") from None
    except ValueError:  # the name holds a NUL byte
        raise InputFileError(p, "cannot read: the name holds a NUL byte") from None
    if reason is not None:
        raise InputFileError(p, reason)
    try:
        reason = _not_regular(os.fstat(fd).st_mode, what)
        if reason is not None:
            raise InputFileError(p, f"{reason} (it changed while it was opened)")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)  # a regular file: reads as usual
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_text(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_BYTES) -> str:
    """The text of the file ``path`` (``what`` it is, e.g. ``"scenario
    file"``, for the messages), a leading UTF-8 byte-order mark dropped.

    At most ``max_bytes + 1`` bytes are ever read: a larger file (or an
    endless one, such as a device) is refused by its size.

    Raises
    ------
    InputFileError
        The file is missing, a directory or another file that is not a
        regular one (:func:`open_regular`), unreadable, over ``max_bytes``
        bytes, or not UTF-8.
    """
    p = Path(path)
    with open_regular(p, what) as f:
        try:
            data = f.read(max_bytes + 1)
        except OSError as e:
            raise InputFileError(p, f"cannot read: {e.strerror or e}") from None
    if len(data) > max_bytes:
        raise InputFileError(p, f"larger than {_size(max_bytes)}, the limit for a {what}; refused unread")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputFileError(p, f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}); a {what} is UTF-8") from None


BOM = b"\xef\xbb\xbf"
"""The UTF-8 byte-order mark."""


def check_csv(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_CSV_BYTES) -> None:
    """Checks the CSV file ``path`` (a ``what``) that another reader (the
    core's, for the ``file`` reference kind) is about to read by its name:
    a regular file (:func:`open_regular`), at most ``max_bytes`` bytes, and
    not starting with a UTF-8 byte-order mark.

    The core's CSV reader takes the mark for part of the first cell (a
    header that starts with it is skipped as a header, a first row of
    numbers is refused as not a number), and it cannot be changed from
    here; so every reference CSV, the scenario's ``file`` kind and the
    node's ``--reference FILE.csv`` alike, is refused with one message
    that says what to do, and both accept and refuse the same files.

    Raises
    ------
    InputFileError
        As :func:`open_regular`; larger than ``max_bytes``; a byte-order mark.
    """
    p = Path(path)
    with open_regular(p, what) as f:
        size = os.fstat(f.fileno()).st_size
        if size > max_bytes:
            raise InputFileError(p, f"larger than {_size(max_bytes)}, the limit for a {what}; refused unread")
        try:
            head = f.read(len(BOM))
        except OSError as e:
            raise InputFileError(p, f"cannot read: {e.strerror or e}") from None
    if head == BOM:
        raise InputFileError(p, f"starts with a UTF-8 byte-order mark, which a {what} in CSV may not have (save it as UTF-8 without one)")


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

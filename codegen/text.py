"""Strings from files into generated text: one escaping function per output language.

Why one module: a champion bundle, a pickle or a network JSON is a file people download and share,
and every string in it (layout and input names, scenario, stored command, metadata) is attacker
controlled. Generated C, MicroPython, DBC, DOT and Makefiles are compiled or run, so such a string
must never reach them as it is: a layout name holding ``*/ ... /*`` once closed a C comment and put
a constructor calling ``system()`` into the SITL firmware. Each function here turns any string into
text that is inert in one place of one language (a comment, a string literal, a label), whatever it
contains, and ``checked_identifier`` refuses what must be a name. Templates get them as Jinja2
filters (``codegen.templating``), and the environment's ``finalize`` refuses control and non-ASCII
characters in anything interpolated, so a template that forgets a filter fails loudly instead of
emitting a stray newline.

The escaped forms are lossy on purpose where the language has no escape (comments, DBC): a
comment only has to tell a reader what the value was, not round-trip it.
"""

from __future__ import annotations

import keyword
import re

__all__ = [
    "IDENTIFIER_RE", "C_RESERVED", "is_identifier", "checked_identifier", "printable", "c_comment",
    "c_string", "py_comment", "py_string", "dot_string", "dbc_string", "make_word", "FILTERS",
]

# A name that may appear in generated code: ASCII letter or underscore, then letters, digits, _.
IDENTIFIER_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}\Z")

# C99 keywords and the names the generated code or its headers define, case-folded.
C_RESERVED = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union
    unsigned void volatile while _bool _complex _imaginary bool true false main errno
    """.split()
)


def is_identifier(text: object) -> bool:
    """Whether `text` is a plain ASCII identifier (no keyword check)."""
    return isinstance(text, str) and IDENTIFIER_RE.match(text) is not None


def checked_identifier(text: object, what: str = "name") -> str:
    """`text` if it is an identifier usable in C and in Python, else `ValueError` saying why.

    Both languages, because one export name becomes a C prefix and a MicroPython module name.
    """
    if not is_identifier(text):
        raise ValueError(f"{what} {text!r} is not an identifier (ASCII letters, digits and _, "
                         "starting with a letter or _, at most 64 characters)")
    assert isinstance(text, str)
    if text.lower() in C_RESERVED or keyword.iskeyword(text) or keyword.issoftkeyword(text) or text in (
            "None", "True", "False"):
        raise ValueError(f"{what} {text!r} is a reserved word in C or Python")
    return text


def printable(text: object, limit: int = 200) -> str:
    """`text` as printable ASCII on one line: other characters become '?', long text is cut."""
    s = "".join(ch if " " <= ch <= "~" else "?" for ch in str(text))
    return s if len(s) <= limit else s[: limit - 3] + "..."


def c_comment(text: object, limit: int = 200) -> str:
    """Text that is inert inside a C ``/* ... */`` comment (and a ``//`` one).

    One line, printable ASCII, no ``*/`` or ``/*``, no trigraph (``??/`` is a backslash under
    -std=c99), and no trailing backslash (which would splice a ``//`` comment onto the next line).
    """
    s = printable(text, limit)
    while True:
        t = s.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")
        if t == s:
            break
        s = t
    return s.rstrip("\\")


def c_string(text: object, limit: int = 200) -> str:
    """A complete C string literal (with its quotes) holding `text`'s bytes.

    Printable ASCII other than ``"``, ``\\`` and ``?`` is kept; every other byte is a 3-digit octal
    escape (octal, not hex: a hex escape swallows following hex digits).
    """
    out = []
    for b in str(text)[:limit].encode("utf-8", "replace"):
        ch = chr(b)
        out.append(ch if " " <= ch <= "~" and ch not in '"\\?' else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def py_comment(text: object, limit: int = 200) -> str:
    """Text that is inert after ``#`` in Python: one line of printable ASCII."""
    return printable(text, limit)


def py_string(text: object, limit: int = 200) -> str:
    """A complete Python (and MicroPython) string literal holding `text`, ASCII-only."""
    s = str(text)[:limit]
    out = []
    for ch in s:
        if " " <= ch <= "~" and ch not in "'\\":
            out.append(ch)
        elif ord(ch) < 0x100:
            out.append(f"\\x{ord(ch):02x}")
        elif ord(ch) < 0x10000:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(f"\\U{ord(ch):08x}")
    return "'" + "".join(out) + "'"


def dot_string(text: object, limit: int = 200) -> str:
    """A complete Graphviz quoted string; ``\\n`` in `text` stays a label line break."""
    lines = [printable(part, limit) for part in str(text).split("\n")]
    body = "\\n".join(line.replace("\\", "\\\\").replace('"', '\\"') for line in lines)
    return '"' + body + '"'


def dbc_string(text: object, limit: int = 200) -> str:
    """Text for inside a DBC ``CM_ "..."`` comment, which has no escapes: quotes and backslashes go."""
    return printable(text, limit).replace('"', "'").replace("\\", "/")


_MAKE_WORD = re.compile(r"[A-Za-z0-9_./+-]{1,200}\Z")


def make_word(text: object) -> str:
    """`text` if it is safe as one word in a Makefile or a shell command line, else `ValueError`.

    Why refuse rather than escape: make and sh quote differently, and the words that reach a
    Makefile (names, file names) are identifiers anyway.
    """
    if not isinstance(text, str) or not _MAKE_WORD.match(text) or text.startswith("-"):
        raise ValueError(f"{text!r} cannot be used as a Makefile word")
    return text


# The Jinja2 filters every template environment gets (codegen.templating).
FILTERS = {
    "c_comment": c_comment,
    "c_string": c_string,
    "py_comment": py_comment,
    "py_string": py_string,
    "dot_string": dot_string,
    "dbc_string": dbc_string,
    "make_word": make_word,
}

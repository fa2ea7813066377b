"""Text that generated code carries in its comments, made safe for C and ST.

A comment of generated code holds text that is partly the user's own: a session folder's
name, a scenario file's path, a refusal naming them. Replacing the closers (``*/``,
``*)``) is not enough: under ``-std=c99`` or ``c11`` a ``??/`` trigraph is a backslash,
and a backslash before a newline splices the next line onto this one, so ``??/`` +
newline + ``/`` re-forms ``*/`` in the compiler's eyes; an ST ``(*`` opens a nested
comment in compilers that nest them. So the text is filtered by an allow-list, not a
deny-list: every character outside :data:`COMMENT_CHARACTERS` becomes ``_``.

What the allow-list leaves out, and so makes impossible in a comment:

- ``*``: no ``/*``, ``*/``, ``(*`` or ``*)`` can form, in C or in ST;
- ``?``: no trigraph (every trigraph begins ``??``);
- ``\\``: no line splice (nor an escape);
- ``{``, ``}``: no ST pragma (CODESYS, TwinCAT) and no ``{*`` comment form;
- control characters (newline, carriage return, tab, form feed, NUL) and everything
  beyond ASCII: a comment line is one line of printable ASCII, whatever the encoding
  the compiler assumes.

``/`` and ``(`` and ``)`` are kept: without ``*`` they close nothing (``//`` inside a
block comment is text in C99 and in IEC 61131-3).
"""

from __future__ import annotations

import string

COMMENT_CHARACTERS = frozenset(string.ascii_letters + string.digits
                               + " !\"#$%&'()+,-./:;<=>@[]^_`|~")
REPLACEMENT = "_"


def comment_text(text: str) -> str:
    """``text`` with every character outside :data:`COMMENT_CHARACTERS` replaced by
    ``_`` (one for one): safe inside a C block comment and an ST ``(* *)`` comment."""
    return "".join(c if c in COMMENT_CHARACTERS else REPLACEMENT for c in str(text))

"""Span-preserving tokenizer of one G-code line (RS274/NGC as LinuxCNC reads it).

A line is tokenized into words (letter + number, with the exact column span of the number so the
writer can replace only the digits), comments and a few whole-line markers. Nothing is normalized:
the writer copies every byte it does not deliberately change.

Accepted inside a line: `( )` comments (no nesting, as in RS274/NGC), `;` comments to the end of
line, any case, spaces and tabs between a letter, its sign and its digits (`X  16.339`, `x - 1.5`),
numbers `.5`, `0.`, `+1`, a leading block-delete `/`, `%` lines, non-ASCII bytes in comments.
Parameters and expressions (`#1`, `#<depth>`, `[...]`) and O-words are *detected*, never evaluated:
the interpreter refuses them (or passes them through) with their column.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from solver.errors import GcodeError, UnsupportedGcodeError

#: A number as RS274/NGC writes it: optional sign, digits with an optional point, or `.5`.
NUMBER = r"[+-]?[ \t]*(?:\d+\.?\d*|\.\d+)"

#: One word: letter, optional blanks, number. Group 1 letter, group 2 number (may hold blanks).
WORD_RE = re.compile(r"([A-Za-z])[ \t]*(" + NUMBER + r")", re.A)

#: A line without comments, parameters or O-words: the fast path of the interpreter.
PLAIN_LINE_RE = re.compile(r"[ \t]*/?(?:[ \t]*[A-Za-z][ \t]*" + NUMBER + r")*[ \t]*", re.A)

_TOKEN_RE = re.compile(
    r"(?P<ws>[ \t\r\f\v]+)"
    r"|(?P<comment>\([^)]*\))"
    r"|(?P<semi>;.*)"
    r"|(?P<word>([A-Za-z])[ \t]*(" + NUMBER + r"))"
    r"|(?P<bad>.)",
    re.S | re.A,  # ASCII digits only: float() would read other scripts' digits
)

#: An O-word line (`o100 sub`, `o<name> call`, `O[#1] ...`), after an optional N word.
OWORD_RE = re.compile(
    r"[ \t]*/?[ \t]*(?:[Nn][ \t]*\d+(?:\.\d*)?[ \t]*)?[Oo][ \t]*(?:<|\d|\[|#)", re.A)

#: A pure parameter assignment `#1 = ...` / `#<name> = ...` (no motion on the line).
ASSIGN_RE = re.compile(
    r"[ \t]*/?[ \t]*#[ \t]*(?:<(?P<name>[^>]*)>|(?P<num>\d+))[ \t]*=", re.A)

PERCENT_RE = re.compile(r"[ \t]*%")

_EXPR_AFTER_LETTER_RE = re.compile(r"[ \t]*[+-]?[ \t]*(?:[#\[]|[A-Za-z]+[ \t]*\[)")


@dataclass(slots=True)
class Word:
    """One word of a line: `letter` upper-cased, `number` the digits as written (blanks kept).

    `start`/`end` are 0-based columns of the whole word, `num_start` of its number, in the line.
    """

    letter: str
    number: str
    start: int
    num_start: int
    end: int

    @property
    def value(self) -> float:
        return float(self.number.replace(" ", "").replace("\t", ""))


@dataclass(slots=True)
class TokenizedLine:
    """All tokens of one physical line (without its line ending)."""

    words: list[Word] = field(default_factory=list)
    comments: list[tuple[int, int]] = field(default_factory=list)  # (start, end) columns
    block_delete: bool = False
    percent: bool = False
    oword: bool = False
    #: 0-based column of the first parameter / expression character outside comments, or None.
    expression_col: int | None = None


def tokenize_line(text: str, line: int) -> TokenizedLine:
    """Tokenize `text` (one line, no line ending); `line` is its 1-based number for errors.

    Raises GcodeError (naming line and 1-based column) on an unclosed comment or a character that
    cannot start a word. Parameters/expressions and O-words are flagged, not raised.
    """
    out = TokenizedLine()
    if PERCENT_RE.match(text):
        out.percent = True
        return out
    if OWORD_RE.match(text):
        out.oword = True
    first_code = True
    for m in _TOKEN_RE.finditer(text):
        kind = m.lastgroup
        if kind == "ws":
            continue
        if kind == "comment" or kind == "semi":
            out.comments.append((m.start(), m.end()))
            continue
        if kind == "word":
            first_code = False
            out.words.append(Word(m.group(5).upper(), m.group(6), m.start(), m.start(6), m.end()))
            continue
        ch = m.group()
        col = m.start()
        if ch == "/" and first_code and not out.words:
            out.block_delete = True
            first_code = False
            continue
        if ch == "(":
            raise GcodeError("unclosed comment: '(' without ')'", line=line, column=col + 1)
        if ch.isalpha() and _EXPR_AFTER_LETTER_RE.match(text, col + 1):
            ch = "#"  # a letter whose value is a parameter or an expression: `X[#1+2]`, `Z#<d>`
        if ch in "#[<" or out.oword or out.expression_col is not None:
            # Everything after the first expression character belongs to an expression or an
            # O-word statement that is never evaluated; the interpreter decides what to do.
            if out.expression_col is None and not out.oword:
                out.expression_col = col
            if out.oword and out.expression_col is None and ch in "#[":
                out.expression_col = col
            continue
        if ch in "@^":
            raise UnsupportedGcodeError(
                f"polar coordinate word {ch!r} is not supported", line=line, column=col + 1)
        if ch.isalpha():
            raise GcodeError(f"letter '{ch}' without a number", line=line, column=col + 1)
        raise GcodeError(f"unexpected character {ch!r}", line=line, column=col + 1)
    return out


def split_lines(text: str) -> tuple[list[str], list[str]]:
    """Split `text` into line contents and their endings ("\\r\\n", "\\n" or "" for the last).

    `"".join(c + e for c, e in zip(*split_lines(t))) == t` always holds. A final empty line after
    the last newline is not a line (so a file ending in a newline has no extra empty line).
    """
    parts = text.split("\n")
    last = parts.pop()
    if "\r" not in text:
        contents = parts
        endings = ["\n"] * len(parts)
    else:
        contents = [p[:-1] if p.endswith("\r") else p for p in parts]
        endings = ["\r\n" if p.endswith("\r") else "\n" for p in parts]
    if last:
        contents.append(last)
        endings.append("")
    return contents, endings

"""Diagnostics: user errors with a source location, printed like clang/rustc.

    FILE:LINE:COL: error: MESSAGE
       LINE | source line
            |     ^
    hint: HINT
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Loc:
    """A position in a source file (1-based line and column)."""

    file: str
    line: int = 0
    col: int = 0

    def __str__(self) -> str:
        if self.line:
            return f"{self.file}:{self.line}:{self.col}"
        return self.file


_SOURCES: dict[str, str] = {}


def register_source(file: str, text: str) -> None:
    """Remember a file's text so that diagnostics can quote its lines."""
    _SOURCES[file] = text


def source_line(loc: Loc) -> str | None:
    text = _SOURCES.get(loc.file)
    if text is None:
        try:
            text = Path(loc.file).read_text()
        except OSError:
            return None
    lines = text.splitlines()
    if 1 <= loc.line <= len(lines):
        return lines[loc.line - 1]
    return None


@dataclass
class Note:
    loc: Loc | None
    message: str


class BgcError(Exception):
    """A user error: bad model text, an impossible causality, bad arguments."""

    def __init__(self, message: str, loc: Loc | None = None, hint: str | None = None,
                 notes: list[Note] | None = None):
        super().__init__(message)
        self.message = message
        self.loc = loc
        self.hint = hint
        self.notes = notes or []

    def format(self) -> str:
        out = [format_diagnostic("error", self.message, self.loc)]
        for note in self.notes:
            out.append(format_diagnostic("note", note.message, note.loc))
        if self.hint:
            out.append(f"hint: {self.hint}")
        return "\n".join(out)

    def __str__(self) -> str:
        return self.format()


def format_diagnostic(kind: str, message: str, loc: Loc | None) -> str:
    """One diagnostic: the location line, then the quoted source with a caret."""
    if loc is None:
        return f"bgc: {kind}: {message}"
    head = f"{loc}: {kind}: {message}"
    line = source_line(loc) if loc.line else None
    if line is None:
        return head
    gutter = f"{loc.line:5d} | "
    caret = " " * (len(gutter) - 2) + "| " + " " * max(loc.col - 1, 0) + "^"
    return f"{head}\n{gutter}{line}\n{caret}"


@dataclass
class Diagnostics:
    """Non-fatal findings of a pass (warnings and notes), kept for `bgc check`."""

    items: list[tuple[str, str, Loc | None]] = field(default_factory=list)

    def note(self, message: str, loc: Loc | None = None) -> None:
        self.items.append(("note", message, loc))

    def warning(self, message: str, loc: Loc | None = None) -> None:
        self.items.append(("warning", message, loc))

    def format(self) -> str:
        return "\n".join(format_diagnostic(k, m, l) for k, m, l in self.items)

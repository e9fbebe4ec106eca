"""Errors holocon raises; the CLI maps them to messages and exit codes in one place."""

from __future__ import annotations

from dataclasses import dataclass

EXIT_OK = 0
EXIT_SYSTEM = 1  # a system could not be processed: invalid content, failed derivation or solve
EXIT_USAGE = 2  # the command line itself is wrong


def counted(count: int, noun: str) -> str:
    """`count` and the noun, plural unless the count is 1 ("1 constraint", "2 constraints", "0 constraints")."""
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


class HoloconError(Exception):
    """Base class of every error holocon reports to a user (never a traceback)."""

    exit_code: int = EXIT_SYSTEM

    def __init__(self, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def format(self) -> str:
        """The message as printed on stderr, with its hint line."""
        text = f"error: {self.message}"
        if self.hint:
            text += f"\n  hint: {self.hint}"
        return text


@dataclass(frozen=True)
class SourcePosition:
    """A place in a system file: 1-based line and column."""

    file: str
    line: int
    column: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


class SystemFileError(HoloconError):
    """Invalid content of a system file, located at file:line:column."""

    def __init__(
        self, message: str, position: SourcePosition | None, hint: str | None = None
    ) -> None:
        super().__init__(message, hint)
        self.position = position

    def format(self) -> str:
        """`FILE:LINE:COL: error: message` plus the hint line."""
        prefix = f"{self.position}: " if self.position else ""
        return prefix + super().format()


class ExpressionError(HoloconError):
    """An expression that the whitelist parser refuses; offset is 0-based in the text."""

    def __init__(self, message: str, offset: int = 0, hint: str | None = None) -> None:
        super().__init__(message, hint)
        self.offset = offset


class DerivationError(HoloconError):
    """The symbolic derivation failed (for example a singular mass matrix)."""


class SolveError(HoloconError):
    """Integration or closed-form solution failed."""


class UsageError(HoloconError):
    """A command-line value is wrong (exit status 2)."""

    exit_code = 2


class StageTimeout(HoloconError):
    """Symbolic work on one system exceeded its time budget."""

"""The one error type for bad input: it names the file, the field and what was expected."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad input from a user: a file, a field in it, and what was expected there.

    The message is one line, e.g.
    ``capture/camera.json: field 'fx': expected a positive number, got 'abc'``.
    """

    def __init__(
        self, source: str | Path | None, field: str | None, expected: str, got: object = None
    ) -> None:
        self.source = None if source is None else str(source)
        self.field = field
        self.expected = expected
        self.got = got
        parts = []
        if self.source:
            parts.append(f"{self.source}:")
        if field:
            parts.append(f"field '{field}':")
        parts.append(f"expected {expected}")
        msg = " ".join(parts)
        if got is not None:
            shown = repr(got) if not isinstance(got, str) else f"'{got}'"
            if len(shown) > 120:
                shown = shown[:117] + "..."
            msg += f", got {shown}"
        super().__init__(msg.replace("\n", " "))

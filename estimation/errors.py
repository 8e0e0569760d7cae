"""The one exception the estimation core raises for a user's input."""

from __future__ import annotations


class InputError(ValueError):
    """A trial bundle, calibration or sensor file that cannot be used as it is.

    The message names the file, and the row and field where they are known, in a
    sentence a therapist or a clinic's IT person can act on, e.g.
    ``encoder.csv row 88: time_s goes backwards (12.4 after 12.5)``.

    Parameters
    ----------
    message : str
        What is wrong, without the location prefix.
    file : str, optional
        The file's name inside the bundle.
    row : int, optional
        1-based data row (the header is row 0), or the frame index for per-frame files.
    field : str, optional
        Column or JSON field name.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        row: int | None = None,
        field: str | None = None,
    ) -> None:
        self.file = file
        self.row = row
        self.field = field
        self.detail = message
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.file:
            where.append(self.file)
        if self.row is not None:
            where.append(f"row {self.row}")
        prefix = " ".join(where)
        if self.field:
            prefix = f"{prefix}: {self.field}" if prefix else self.field
        return f"{prefix}: {self.detail}" if prefix else self.detail

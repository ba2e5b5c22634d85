"""Geosoft XYZ (ASCII) survey files as the arrays `Client.localize` and `Client.targets` take,
read as the command line reads them (docs/API.md): lines beginning with "/" are comments, the
last one before the first sample with as many names as it has values (else the last one)
naming the columns with the CSV's names; "Line N" and
"Tie N" rows begin a survey line (without a `line` column the samples below are on line N, a
tie line on line -N); values are separated by spaces, tabs or commas; "*", Geosoft's dummy, is
refused with its line (a sample needs every value its columns name)."""

from __future__ import annotations

import os
import re
from typing import Any

import numpy as np

_READINGS = [f"s{k}_{a}_nt" for k in range(1, 5) for a in "xyz"]
_HEADINGS = (["x_m", "y_m", "z_m", "heading_deg"] + _READINGS, ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "heading_deg"] + _READINGS)
_SPLIT = re.compile(r"[\s,]+")


def _line_row(fields: list[str]) -> int | None:
    if len(fields) != 2 or fields[0].lower() not in ("line", "tie"):
        return None
    try:
        n = int(fields[1])
    except ValueError:
        raise ValueError(f"{fields[0]} {fields[1]}: a line's number must be a whole number") from None
    if fields[0].lower() == "tie":
        if n == 0:
            raise ValueError("Tie 0: a tie line is numbered -N, and -0 is line 0")
        return -n
    return n


def read_xyz(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The samples of a Geosoft XYZ file as keyword arguments of `Client.targets` and
    `Client.localize`: position_m (n, 3), heading_deg (n,) or attitude_deg (n, 3), readings_nt
    (n, 4, 3), and line (n,) and time_s (n,) when the file has them. A ValueError names the
    file's line and column of what it cannot read."""
    header: list[str] | None = None
    comments: list[list[str]] = []
    line: int | None = None
    rows: list[list[float]] = []
    lines: list[float] = []
    made_line = False
    with open(path, encoding="utf-8") as f:
        for at, text in enumerate(f, start=1):
            text = text.strip()
            if text.startswith("/"):
                names = [n for n in _SPLIT.split(text[1:]) if n]
                if names and not rows:
                    comments.append(names)
                continue
            fields = [v for v in _SPLIT.split(text) if v]
            if not fields:
                continue
            try:
                n = _line_row(fields)
            except ValueError as e:
                raise ValueError(f"{path}: line {at}: {e}") from None
            if n is not None:
                line = n
                continue
            if not rows:
                if not comments:
                    raise ValueError(f"{path}: line {at}: a sample before any comment line naming the columns")
                header = next((c for c in reversed(comments) if len(c) == len(fields)), comments[-1])
                made_line = "line" not in header
                fixed = next((h for h in _HEADINGS if header[: len(h)] == h), None)
                extras = header[len(fixed):] if fixed else None
                if fixed is None or extras not in ([], ["line"], ["time_s"], ["line", "time_s"]):
                    raise ValueError(f"{path}: line {at}: the columns must be the CSV's, {', '.join(_HEADINGS[0])} "
                                     f"(or roll_deg, pitch_deg, heading_deg), then line, time_s; they are {', '.join(header)}")
            assert header is not None
            if len(fields) != len(header):
                raise ValueError(f"{path}: line {at}: {len(fields)} values, the header names {len(header)}")
            if "*" in fields:
                c = fields.index("*")
                raise ValueError(f"{path}: line {at}: column {c + 1} ({header[c]}) is * (Geosoft's dummy: no value); "
                                 "a sample needs every value its columns name")
            try:
                rows.append([float(v) for v in fields])
            except ValueError:
                bad = next(i for i, v in enumerate(fields) if not _is_number(v))
                raise ValueError(f"{path}: line {at}, column {bad + 1} ({header[bad]}): not a number: {fields[bad]!r}") from None
            if made_line:
                if line is None:
                    raise ValueError(f"{path}: line {at}: a sample before any `Line N` row, in a file with no line column")
                lines.append(float(line))
    if header is None or not rows:
        raise ValueError(f"{path}: no samples")
    a = np.array(rows, dtype=float)
    col = {name: i for i, name in enumerate(header)}
    out: dict[str, Any] = {"position_m": a[:, 0:3]}
    if "roll_deg" in col:
        out["attitude_deg"] = a[:, 3:6]
    else:
        out["heading_deg"] = a[:, 3]
    first = col["s1_x_nt"]
    out["readings_nt"] = a[:, first : first + 12].reshape(-1, 4, 3)
    if made_line:
        out["line"] = np.array(lines)
    elif "line" in col:
        out["line"] = a[:, col["line"]]
    if "time_s" in col:
        out["time_s"] = a[:, col["time_s"]]
    return out


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True

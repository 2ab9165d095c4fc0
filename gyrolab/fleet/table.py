"""fleet.csv's columns, and the table of a fleet's rows with their types."""

from __future__ import annotations

from .._lazy import lazy_import

pd = lazy_import("pandas")

__all__ = ["COLUMNS", "to_frame"]

#: The columns of fleet.csv / fleet.parquet, in order.
COLUMNS = (
    "log", "kind", "group", "path", "sensor", "axis", "term", "term_name", "value", "uncertainty",
    "upper_limit", "unit", "status", "message", "input_sha256", "samples", "sample_rate_hz",
    "runs", "between_run_std", "chi2", "dof", "p_value", "fleet_median", "deviation", "robust_z", "flags",
)


def to_frame(rows):
    """fleet.csv as a DataFrame: `rows` (dicts) under :data:`COLUMNS`, a missing column empty.

    Numbers are float64 (missing: NaN), counts nullable Int64, texts str (missing: empty).
    """
    frame = pd.DataFrame([{c: r.get(c) for c in COLUMNS} for r in rows], columns=list(COLUMNS))
    for c in ("value", "uncertainty", "upper_limit", "sample_rate_hz", "between_run_std", "chi2", "p_value",
              "fleet_median", "deviation", "robust_z"):
        frame[c] = pd.to_numeric(frame[c], errors="coerce").astype("float64")
    for c in ("samples", "runs", "dof"):
        frame[c] = pd.array(frame[c].where(frame[c].notna(), None), dtype="Int64")
    for c in ("log", "kind", "group", "path", "sensor", "axis", "term", "term_name", "unit", "status", "message",
              "input_sha256", "flags"):
        frame[c] = frame[c].where(frame[c].notna(), "").astype(str)
    return frame

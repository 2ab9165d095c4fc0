"""Where gyrolab's files are, derived from the package's own location.

Never from the working directory: notebooks, tests and the command line all
find the data and the notebooks the same way wherever the project is cloned.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["PACKAGE_DIR", "PROJECT_DIR", "DATA_DIR", "RAW_DIR", "NOTEBOOK_DIR", "REPORT_DIR", "resolve"]

#: The installed package's folder.
PACKAGE_DIR = Path(__file__).resolve().parent
#: The project checkout (the folder holding pyproject.toml) when gyrolab is
#: installed in development mode from a clone, as `make` does.
PROJECT_DIR = PACKAGE_DIR.parent
#: Raw logs (immutable) and their recorded parameters.
DATA_DIR = PROJECT_DIR / "data"
RAW_DIR = DATA_DIR / "raw"
#: The parameterised notebooks that papermill executes.
NOTEBOOK_DIR = PROJECT_DIR / "notebooks"
#: Where `make report` writes.
REPORT_DIR = PROJECT_DIR / "reports"


def resolve(path):
    """Resolve a path given relative to the project folder (as notebook parameters are).

    Parameters
    ----------
    path : str or Path
        Absolute, or relative to the project checkout (e.g. ``"data/raw/static_short.csv"``).

    Returns
    -------
    Path
        The absolute path; the working directory plays no part.
    """
    p = Path(path).expanduser()
    return p if p.is_absolute() else PROJECT_DIR / p

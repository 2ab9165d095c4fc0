"""Which logs a fleet runs, and the folder name each gets in OUT.

The command line's LOG arguments are files, ROS 2 bag folders, folders of logs
or glob patterns (:func:`find_logs`); one log alone is a single run, not a
fleet (:func:`is_single_log`). Each log's outputs go into ``OUT/<name>/``, the
name its file name with parent folders prepended where names collide
(:func:`log_names`), stable from run to run.
"""

from __future__ import annotations

import glob
import os
import re
from pathlib import Path

from ..errors import GyrolabError
from ..io import PARQUET_SUFFIXES, ROS_SUFFIXES, TEXT_SUFFIXES
from ..io.rawlog import meta_path

__all__ = ["FLEET_FILES", "find_logs", "inside", "is_single_log", "log_names"]

#: The fleet's own files in OUT (no log may take these names).
FLEET_FILES = ("fleet.csv", "fleet.parquet", "fleet.html")

_GLOB_CHARS = re.compile(r"[*?\[]")


def _log_suffix(path):
    suffixes = [s.lower() for s in path.suffixes]
    last = suffixes[-1] if suffixes else ""
    if last == ".gz" and len(suffixes) >= 2:
        return suffixes[-2] in TEXT_SUFFIXES
    return last in TEXT_SUFFIXES or last in PARQUET_SUFFIXES or last in ROS_SUFFIXES


def _is_bag_folder(path):
    return path.is_dir() and (path / "metadata.yaml").is_file()


def inside(path, folder):
    """Whether `path` is `folder` or under it (resolved; False for no folder)."""
    if folder is None:
        return False
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def _logs_in_folder(folder, exclude):
    """The logs under `folder`: files with a log suffix and ROS 2 bag folders, sorted, recursively."""
    found = []
    for dirpath, dirnames, filenames in os.walk(folder):
        here = Path(dirpath)
        keep = []
        for d in sorted(dirnames):
            sub = here / d
            if d.startswith(".") or d.endswith(".gyrolab") or inside(sub, exclude):
                continue  # hidden folders, single-run output folders and the fleet's own output
            if _is_bag_folder(sub):
                found.append(sub)
            else:
                keep.append(d)
        dirnames[:] = keep
        for name in sorted(filenames):
            p = here / name
            if name.startswith(".") or not _log_suffix(p):
                continue
            if name.endswith(".reference.csv") and meta_path(here / (name[:-len(".reference.csv")] + ".csv")).is_file():
                continue  # a raw log's reference file: the log is its <stem>.csv
            found.append(p)
    return sorted(found)


def is_single_log(specs):
    """Whether `specs` (the command line's LOG arguments) name one log: a file or a ROS 2 bag folder.

    One log is characterised as a single run (outputs straight into OUT); a
    folder of logs, a glob pattern or several arguments make a fleet. A single
    path that does not exist counts as one log (its reader says so).
    """
    if len(specs) != 1:
        return False
    p = Path(specs[0])
    if p.exists():
        return p.is_file() or _is_bag_folder(p)
    return not _GLOB_CHARS.search(str(specs[0]))


def find_logs(specs, *, exclude=None):
    """The logs that `specs` name: files, ROS 2 bag folders, folders of logs, glob patterns.

    Parameters
    ----------
    specs : sequence of str or Path
        Each a log file, a ROS 2 bag folder (holding ``metadata.yaml``), a
        folder (every log under it, recursively: files ending in a suffix
        :func:`gyrolab.io.detect_format` knows, and bag folders; hidden entries,
        ``*.gyrolab`` output folders and a raw log's ``.reference.csv`` are
        left out), or a glob pattern (``logs/*.parquet``, ``**`` recursive)
        that the shell did not expand.
    exclude : Path, optional
        A folder whose contents are never taken (the fleet's output folder).

    Returns
    -------
    list of Path
        In the order given (a folder's logs sorted), each once (by resolved path).

    Raises
    ------
    GyrolabError
        A path that does not exist, a pattern or folder that holds no log.
    """
    found = []
    for spec in specs:
        p = Path(spec)
        if p.exists():
            matches = [p]
        elif _GLOB_CHARS.search(str(spec)):
            matches = [Path(m) for m in sorted(glob.glob(str(spec), recursive=True))]
            if not matches:
                raise GyrolabError(f"{spec}: the pattern matches no file; check it (quote it to let gyrolab expand it)")
        else:
            raise GyrolabError(f"{spec}: no such file or folder; check the path")
        for m in matches:
            if m.is_dir() and not _is_bag_folder(m):
                logs = _logs_in_folder(m, exclude)
                if not logs and p.exists():
                    raise GyrolabError(
                        f"{m}: the folder holds no log (.csv, .tsv, .txt, .dat, .parquet, .bag, .db3, .mcap or a "
                        "ROS 2 bag folder); check the path"
                    )
                found.extend(logs)
            elif _log_suffix(m) or _is_bag_folder(m) or p.exists():
                found.append(m)  # named explicitly: its reader judges it
    seen, unique = set(), []
    for m in found:
        key = m.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(m)
    if not unique:
        raise GyrolabError(f"{' '.join(str(s) for s in specs)}: no log found; check the paths")
    return unique


def log_names(paths):
    """Distinct folder names for `paths`: the file name, with parent folders prepended where names collide.

    ``a/imu.csv`` and ``b/imu.csv`` become ``a--imu.csv`` and ``b--imu.csv``; a
    log named like one of the fleet's own files (:data:`FLEET_FILES`) is treated
    as colliding. A name depends only on the logs it collides with, so a rerun
    of the same fleet finds its folders again. Names are compared case-blind
    (for case-insensitive file systems).

    Parameters
    ----------
    paths : sequence of Path

    Returns
    -------
    list of str
    """
    parts = [Path(os.path.abspath(p)).parts[1:] for p in paths]  # without the root
    depth = [1] * len(paths)

    def name(i):
        return "--".join(parts[i][-depth[i]:])

    reserved = {f.lower() for f in FLEET_FILES}
    while True:
        names = [name(i) for i in range(len(paths))]
        counts = {}
        for n in names:
            counts[n.lower()] = counts.get(n.lower(), 0) + 1
        grow = [i for i, n in enumerate(names)
                if (counts[n.lower()] > 1 or n.lower() in reserved) and depth[i] < len(parts[i])]
        if not grow:
            break
        for i in grow:
            depth[i] += 1
    taken, out = set(), []
    for n in names:  # still equal after every parent was used: a numbered suffix, in order given
        unique, k = n, 2
        while unique.lower() in taken or unique.lower() in reserved:
            unique, k = f"{n}-{k}", k + 1
        taken.add(unique.lower())
        out.append(unique)
    return out

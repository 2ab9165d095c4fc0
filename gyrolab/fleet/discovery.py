"""Which logs a fleet runs, the folder name each gets in OUT, and which logs are runs of one unit.

The command line's LOG arguments are files, ROS 2 bag folders, folders of logs
or glob patterns (:func:`find_logs`), each log checked as a single run checks
it before anything reads it (:func:`check_input`: no FIFO, device, socket or
looping link); one log alone is a single run, not a
fleet (:func:`is_single_log`). Each log's outputs go into ``OUT/<name>/``, the
name its file name with parent folders prepended where names collide
(:func:`log_names`), stable from run to run. :func:`assign_groups` takes each
log's unit from a regular expression on its path or from a manifest
(:func:`read_manifest`), and refuses a log given two units or a grouping that
matches no log.
"""

from __future__ import annotations

import csv
import errno
import glob
import os
import re
import stat
from pathlib import Path

from ..errors import GyrolabError, InputError, OptionError, ParameterText
from ..io import DATAFLASH_SUFFIXES, PARQUET_SUFFIXES, ROS_SUFFIXES, TEXT_SUFFIXES, ULOG_SUFFIXES, detect_format
from ..io.rawlog import meta_path

__all__ = ["FLEET_FILES", "assign_groups", "check_input", "find_logs", "inside", "is_single_log", "log_names",
           "read_manifest"]

#: The fleet's own files in OUT (no log may take these names).
FLEET_FILES = ("fleet.csv", "fleet.parquet", "fleet.html")

_GLOB_CHARS = re.compile(r"[*?\[]")


def _log_suffix(path):
    suffixes = [s.lower() for s in path.suffixes]
    last = suffixes[-1] if suffixes else ""
    if last == ".gz" and len(suffixes) >= 2:
        return suffixes[-2] in TEXT_SUFFIXES
    return any(last in known for known in (TEXT_SUFFIXES, PARQUET_SUFFIXES, ROS_SUFFIXES, ULOG_SUFFIXES,
                                           DATAFLASH_SUFFIXES))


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


def check_input(path):
    """Refuse, in one line and as a single run would, a log that no reader should open.

    A regular file or a ROS 2 bag folder passes (its reader judges its
    content). Refused: a symbolic link that loops or leads nowhere, a path that
    cannot be looked at, and what :func:`gyrolab.io.detect_format` refuses
    before it opens anything: a FIFO (a reader would wait for a writer for
    ever), a character or block device (``/dev/zero`` never ends), a socket, a
    folder that is no bag.

    Parameters
    ----------
    path : Path

    Raises
    ------
    InputError
        Naming the path.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InputError("is a symbolic link that loops (it leads back to itself, or through more links than "
                             "the system follows)", "point it at the log file", file=path) from None
        if os.path.islink(path):
            raise InputError(f"is a symbolic link to {os.readlink(path)!r}, which does not exist",
                             "point it at the log file, or remove it", file=path) from None
        raise InputError(f"cannot be looked at ({exc.strerror or exc})", "check the path and its permissions",
                         file=path) from None
    if stat.S_ISREG(mode) or _is_bag_folder(path):
        return
    detect_format(path)  # a FIFO, a device, a socket, a folder without metadata.yaml: the single run's line
    raise InputError("is not a log file", "give a log file saved on disk", file=path)  # detect_format passed it


def _unlistable(exc):
    """os.walk's error handler: a folder that cannot be listed is said, not skipped in silence."""
    raise InputError(f"cannot be listed ({exc.strerror or exc})", "check the folder's permissions",
                     file=exc.filename)


def _logs_in_folder(folder, exclude):
    """The logs under `folder`: files with a log suffix and ROS 2 bag folders, sorted, recursively."""
    found = []
    for dirpath, dirnames, filenames in os.walk(folder, onerror=_unlistable):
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
        A path that does not exist, a pattern or folder that holds no log, a
        log that no reader should open (:func:`check_input`).
    """
    found = []
    for spec in specs:
        p = Path(spec)
        if os.path.islink(p) and not p.exists():
            check_input(p)  # a link that loops or leads nowhere, said as such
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
                        f"{m}: the folder holds no log (.csv, .tsv, .txt, .dat, .parquet, .bag, .db3, .mcap, .ulg, "
                        ".bin or a ROS 2 bag folder); check the path"
                    )
                found.extend(logs)
            elif _log_suffix(m) or _is_bag_folder(m) or p.exists():
                found.append(m)  # named explicitly: its reader judges it
    for m in found:
        check_input(m)  # before a hash or a reader opens it: a FIFO would block it for ever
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


def read_manifest(path):
    """The rows of a manifest CSV (header ``log,unit``): {log: (unit, line)}, a log given two units refused.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        The log as written (a name, file name or path) -> (its unit, the
        1-based line that says so). A row repeated with the same unit is
        taken once.

    Raises
    ------
    InputError
        Naming the file and line: unreadable, no header, a row without a log
        or a unit, a log given two different units.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", "check the manifest's path", file=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"is not UTF-8 text ({exc.reason} at byte {exc.start})", "save the manifest as UTF-8 CSV",
                         file=path) from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None or [h.strip().lower() for h in header[:2]] != ["log", "unit"]:
        raise InputError("the first line must be the header 'log,unit'", "one row per log: its name or path, "
                         "then its unit", file=path, line=1)
    rows = {}
    for line, row in enumerate(reader, start=2):
        if not row or not any(c.strip() for c in row):
            continue
        if len(row) < 2 or not row[0].strip() or not row[1].strip():
            raise InputError("needs a log and a unit", "write 'log,unit', e.g. 'imu_017.csv,unit17'", file=path,
                             line=line)
        log, unit = row[0].strip(), row[1].strip()
        if log in rows and rows[log][0] != unit:
            raise InputError(f"gives the log {log!r} the unit {unit!r}, where line {rows[log][1]} gave it "
                             f"{rows[log][0]!r}", "one unit per log: remove one of the two rows", file=path,
                             line=line)
        rows.setdefault(log, (unit, line))
    return rows


def assign_groups(names, paths, *, group_by=None, manifest=None):
    """The unit of each log, for pooling replicates; logs in no group stand alone.

    Parameters
    ----------
    names : sequence of str
        The logs' names (:func:`log_names`).
    paths : sequence of str or Path
        Their paths, as given.
    group_by : str, optional
        A regular expression searched (``re.search``) in each log's path as
        given (so it can match a folder or a file name): the unit is its first
        group if it has one, else the whole match. A log it does not match (or
        matches with an empty string) is in no group; one that matches no log
        at all is refused.
    manifest : str or Path, optional
        A CSV with the header ``log,unit`` (:func:`read_manifest`); ``log`` is a
        log's name, its file name or its path as given.

    Returns
    -------
    (dict, list of ParameterText)
        Name -> unit (or None), and notes: manifest rows that match no log of
        this run, and logs that a `group_by` leaves in no group.

    Raises
    ------
    GyrolabError
        Both given, a bad regular expression or one that matches no log's path;
        a manifest that cannot be read, gives a log two units (in two rows, or
        by its name in one row and its path in another), or names none of the logs.
    """
    if group_by is not None and manifest is not None:
        raise OptionError("group_by", "{@group_by} and {@manifest} both say which logs are one unit; give one of them")
    groups = {n: None for n in names}
    notes = []
    if group_by is not None:
        try:
            pattern = re.compile(group_by)
        except (re.error, TypeError) as exc:
            raise OptionError("group_by", f"{{@group_by}} {group_by!r} is not a regular expression ({exc})") from None
        for n, p in zip(names, paths):
            m = pattern.search(Path(p).as_posix())
            unit = (m.group(1) if pattern.groups and m.group(1) else m.group(0)) if m else None
            groups[n] = unit or None  # an empty match names no unit
        alone = [n for n in names if groups[n] is None]
        if len(alone) == len(names):
            raise OptionError("group_by", f"{{@group_by}} {group_by!r} matches none of the {len(names)} logs' paths "
                                          f"(e.g. {Path(paths[0]).as_posix()!r}); it is searched in each path as "
                                          "given, the unit its first group: check the pattern")
        if alone:
            notes.append(ParameterText(f"{{@group_by}} leaves {len(alone)} of {len(names)} logs in no unit, each "
                                       f"standing alone: {_some(alone)}"))
    elif manifest is not None:
        table = read_manifest(manifest)
        used = set()
        for n, p in zip(names, paths):
            keys = [k for k in dict.fromkeys((n, Path(p).name, str(p), Path(p).as_posix())) if k in table]
            units = {table[k][0] for k in keys}
            if len(units) > 1:
                said = ", ".join(f"line {table[k][1]} ({k!r}) says {table[k][0]!r}" for k in keys)
                raise InputError(f"puts the log {p} in {len(units)} units: {said}",
                                 "one unit per log: remove all but one of those rows", file=manifest)
            if keys:
                groups[n] = table[keys[0]][0]
                used.update(keys)
        if not table:
            raise InputError("holds no row under its header", "one row per log: its name or path, then its unit",
                             file=manifest)
        if not used:
            raise InputError(f"names none of the {len(names)} logs of this run (e.g. {next(iter(table))!r} on line "
                             f"{next(iter(table.values()))[1]})", "a row's log is a log's name, file name or path as "
                             "given on the command line", file=manifest)
        unused = [k for k in table if k not in used]
        if unused:
            notes.append(ParameterText(f"manifest rows that match no log of this run: {_some(unused)}"))
    return groups, notes


def _some(items, most=10):
    """Items joined for a note, the first `most` of them and how many more."""
    shown = ", ".join(items[:most])
    return shown if len(items) <= most else f"{shown} and {len(items) - most} more"

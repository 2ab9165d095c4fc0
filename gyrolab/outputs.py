"""Output folders as transactions: gyrolab replaces only what it wrote, and a set of files all at once.

Every command that writes a set of results (``gyrolab characterize`` and each
log's folder of a fleet, a fleet's summaries, ``gyrolab fit``, the report's
notebooks, ``gyrolab report`` on a user's log) writes it through one
:class:`OutputFolder`:

1. the files are written into a staging folder inside the output folder
   (``.gyrolab-staging-<pid>-<random>``, unique per run), never into the files
   a reader may be looking at;
2. on success they are swapped in by rename (:func:`os.replace`, atomic per
   file) while SIGINT, SIGTERM and SIGHUP are held back, so an interrupt
   never falls between two renames; a manifest, ``.gyrolab-manifest.json``,
   lists every file gyrolab wrote there with its SHA-256 and size, and is
   written first as a journal (``"pending"``), so a run killed outright
   (SIGKILL, power) is completed by the next run before it starts;
3. on any failure (an exception, SIGINT, a full disk) the staging folder is
   removed: the previous set stays complete and no temporary file is left.

A file outside such a folder that a reader may be looking at while it changes
(a notebook's values file, a Kalibr file, a manifest recovered, a simulated
log and its truth file) is replaced in one step with :func:`atomic_file` (text:
:func:`atomic_write_text`): the new bytes go into a new file beside it,
renamed over it once complete. These are gyrolab's two ways of writing
outputs: a folder's set of files through :class:`OutputFolder`, a file (or a
pair, a log and its description) through :func:`atomic_file`.

What gyrolab may replace or delete is exactly what its manifest lists and
still holds the bytes it wrote. Anything else where it would write (a
user's file, a file changed since, a symbolic link, a file with other hard
links) is refused with one line, before anything is written: gyrolab never
writes through a link and never deletes a file it did not write. An output
folder that is, or lies inside, an input folder (a ROS 2 bag), or an output
name that is an input file, is refused too.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import secrets
import shutil
import signal
import stat
import threading
from pathlib import Path

from .errors import GyrolabError

__all__ = ["LOCK_FILE", "MANIFEST", "NAME_MAX", "OutputError", "OutputFolder", "atomic_file", "atomic_write_text",
           "build_lock", "check_output_folder", "fitting_name", "json_document", "sha256_file", "deferred_signals", "committed_folders"]

#: The manifest of the files gyrolab wrote in an output folder.
MANIFEST = ".gyrolab-manifest.json"
#: The lock file of a build in a folder (:func:`build_lock`).
LOCK_FILE = ".gyrolab-build.lock"
#: Longest file name gyrolab makes [bytes of UTF-8]: the limit of ext4, XFS, Btrfs, APFS and NTFS.
NAME_MAX = 255
_FORMAT = "gyrolab-outputs/1"
_STAGING_PREFIX = ".gyrolab-staging-"
_COMMITTED = []  # the folders whose set this process swapped in, in order (committed_folders)
_DEFERRED = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


class OutputError(GyrolabError):
    """An output folder gyrolab may not write into, or a write that failed (one line, naming the path)."""


@contextlib.contextmanager
def deferred_signals():
    """Hold back SIGINT, SIGTERM and SIGHUP for the duration; deliver the first one caught afterwards.

    Used around the renames of a commit and the removal of a staging folder,
    so that an interrupt lands before or after them, never between two.
    Outside the main thread (where Python cannot set handlers) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {}
    for sig in _DEFERRED:
        previous[sig] = signal.signal(sig, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        if caught:
            signal.raise_signal(caught[0])


def fitting_name(name, suffix=""):
    """`name` followed by `suffix`, shortened to :data:`NAME_MAX` bytes if it is longer.

    A name that fits is returned as it is. A longer one keeps as much of
    `name` as fits (cut at a character, never inside one), then ``-`` and the
    first 12 hexadecimal digits of the SHA-256 of the whole `name`, then
    `suffix`: the same name gives the same short name on every run, and two
    names that differ only after the cut stay apart.

    Parameters
    ----------
    name : str
    suffix : str
        Kept whole (e.g. ``".gyrolab"``).

    Returns
    -------
    str
    """
    whole = name + suffix
    if len(whole.encode("utf-8", "surrogateescape")) <= NAME_MAX:
        return whole
    tag = "-" + hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()[:12]
    room = NAME_MAX - len((tag + suffix).encode("utf-8", "surrogateescape"))
    head = name.encode("utf-8", "surrogateescape")[:max(room, 0)].decode("utf-8", "ignore")
    return head + tag + suffix


def committed_folders():
    """The output folders whose new set this process has swapped in so far, in order (a copy).

    An interrupt held back during a swap (:func:`deferred_signals`) is
    delivered after it: then the folder holds the new set, complete, and a
    command that says what an interrupt left can tell so from this list.

    Returns
    -------
    list of Path
    """
    return list(_COMMITTED)


@contextlib.contextmanager
def build_lock(folder, *, wait=True, what="a build", on_wait=None):
    """Hold the build lock of `folder` (``fcntl.flock`` on its :data:`LOCK_FILE`) for the duration.

    A second build of the same folder waits for the first (`wait`), or is
    refused with one line. The lock goes with the process: a build killed
    outright releases it.

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    wait : bool
        Wait for the lock (default) or raise at once.
    what : str
        What holds the lock, for the message.
    on_wait : callable, optional
        Called with a sentence when the lock is busy and this process waits.

    Raises
    ------
    OutputError
        With ``wait=False``, when another process holds the lock.
    """
    import fcntl  # POSIX only: imported where it is used

    folder = Path(folder)
    check_output_folder(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / LOCK_FILE
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise OutputError(f"{exc.filename or folder}: cannot create the build lock ({exc.strerror or exc}); check "
                          "the path and its permissions") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not wait:
                raise OutputError(f"{folder}: another gyrolab process is building it ({path} is locked); wait for "
                                  f"it to finish, then run {what} again") from None
            if on_wait is not None:
                on_wait(f"{folder}: another gyrolab process is building it; waiting for it to finish")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield path
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def atomic_file(path, *more):
    """Replace a file (or a few together) in one step: yields new paths beside them, renamed over them at the end.

    ::

        with atomic_file(out / "fleet.parquet") as tmp:
            table.to_parquet(tmp)
        with atomic_file(log, truth) as (log_tmp, truth_tmp):
            ...  # a log and the file that describes it: both new, or both old

    Each new path has its target's name, in a private folder beside it
    (``.<name>.<pid>-<random>.tmp/<name>``, the name shortened by
    :func:`fitting_name` when it would be too long: the rename stays on one
    file system, and a writer that goes by the suffix sees the target's). When the
    block ends normally each becomes its target by :func:`os.replace`, in the
    order given, while SIGINT, SIGTERM and SIGHUP are held back
    (:func:`deferred_signals`): a reader sees the old file or the new one,
    never part of one, and a link at a target is replaced, never written
    through. Whatever happens (an error, an interrupt, a full disk), the
    private folders and what is left in them are removed; after a failure
    the targets are as they were.

    Parameters
    ----------
    path, *more : str or Path
        The files to replace (or create); their folders must exist. A target
        may be a folder (a ROS 2 bag) if it does not exist yet.

    Yields
    ------
    Path, or tuple of Path with `more`
        Where to write each new file, in the order of the targets.
    """
    targets = [Path(p) for p in (path, *more)]
    token = f"{os.getpid()}-{secrets.token_hex(4)}"
    folders = [t.with_name(fitting_name(f".{t.name}", f".{token}.tmp")) for t in targets]
    try:
        for folder in folders:
            folder.mkdir()
        news = [folder / t.name for folder, t in zip(folders, targets)]
        yield tuple(news) if more else news[0]
        with deferred_signals():
            for new, target in zip(news, targets):
                os.replace(new, target)
    finally:
        with deferred_signals():
            for folder in folders:
                shutil.rmtree(folder, ignore_errors=True)


def atomic_write_text(path, text):
    """Write `text` (UTF-8) as `path` through :func:`atomic_file`; returns `path` as a Path."""
    path = Path(path)
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def sha256_file(path):
    """SHA-256 of a regular file's bytes, read in 8 MiB blocks (64 hexadecimal digits).

    The one file hash of gyrolab: manifests record it, and
    :func:`gyrolab.io.file_sha256` builds a log's (or a bag folder's) on it.
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 23):
            h.update(chunk)
    return h.hexdigest()


def json_document(path):
    """The JSON object held by the regular file `path` (not a link), or None: missing, unreadable, not an object.

    How a file gyrolab wrote without a manifest (before manifests, or beside a
    log) is recognised by its content.
    """
    path = Path(path)
    if path.is_symlink() or not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _read_manifest(folder):
    """The manifest of `folder` ({} when there is none); an unreadable one is an OutputError."""
    path = folder / MANIFEST
    try:
        st = path.lstat()
    except FileNotFoundError:
        return {}
    if not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{path}: is not a regular file; gyrolab's manifest must be one (remove it)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise OutputError(f"{path}: gyrolab's manifest is unreadable ({exc}); remove the folder's gyrolab "
                          "outputs and the manifest by hand, or choose another output folder") from None
    if not isinstance(data, dict) or data.get("format") != _FORMAT or not isinstance(data.get("files"), dict):
        raise OutputError(f"{path}: is not a gyrolab manifest ({_FORMAT}); move it away or choose another "
                          "output folder")
    return data


def _is_own(path, entry):
    """Whether `path` is still the regular, singly linked file with the bytes gyrolab wrote (`entry`)."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1 or st.st_size != entry.get("bytes"):
        return False
    return sha256_file(path) == entry.get("sha256")


def _why_not_own(path):
    """Why an existing `path` may not be replaced (for the one-line refusal)."""
    st = path.lstat()
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link (gyrolab never writes through links)"
    if stat.S_ISDIR(st.st_mode):
        return "is a folder"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    if st.st_nlink != 1:
        return f"has {st.st_nlink} hard links (gyrolab never writes through links)"
    return "was not written by gyrolab here (or was changed since)"


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _recover(folder):
    """Finish a commit a killed run left half done; remove staging folders of dead runs."""
    manifest = _read_manifest(folder)
    pending = manifest.get("pending")
    if pending:
        staging = folder / pending["staging"]
        for rel in manifest["files"]:
            src = staging / rel
            if src.is_file() and not src.is_symlink():
                (folder / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, folder / rel)
        for rel in pending.get("remove", []):
            (folder / rel).unlink(missing_ok=True)
        final = {k: v for k, v in manifest.items() if k != "pending"}
        atomic_write_text(folder / MANIFEST, json.dumps(final, indent=2, sort_keys=True) + "\n")
        shutil.rmtree(staging, ignore_errors=True)
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return
    for entry in entries:
        if not entry.name.startswith(_STAGING_PREFIX) or not entry.is_dir(follow_symlinks=False):
            continue
        try:
            pid = int(entry.name[len(_STAGING_PREFIX):].split("-")[0])
        except ValueError:
            continue
        if pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(entry.path, ignore_errors=True)


def _inside(path, folder):
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


def check_output_folder(folder, names=(), *, inputs=(), adopt=None):
    """Refuse, with one line, an output folder gyrolab may not write `names` into.

    Nothing is written. The same checks run again when an :class:`OutputFolder`
    commits; calling this first only refuses before a long analysis.

    Parameters
    ----------
    folder : str or Path
        The output folder (it need not exist).
    names : iterable of str
        File names (relative to `folder`) gyrolab means to write.
    inputs : iterable of str or Path
        The files or folders the run reads.
    adopt : callable, optional
        ``adopt(folder) -> bool``: whether a folder with no manifest is
        recognisably one gyrolab wrote before manifests existed; its regular,
        singly linked files under `names` may then be replaced.

    Raises
    ------
    OutputError
        `folder` is a file, lies in an input folder, or holds something under
        one of `names` that gyrolab may not replace (not in its manifest, changed
        since, a link), or a name is an input file.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{folder}: is a file, not a folder; choose a folder for the outputs")
    for parent in [folder, *folder.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{parent}: is a file, so {folder} cannot be created; choose another folder")
            break
    real = folder.resolve()
    resolved_inputs = []
    for item in inputs:
        item = Path(item)
        if not item.exists():
            continue
        r = item.resolve()
        resolved_inputs.append((item, r))
        if item.is_dir() and (real == r or _inside(real, r)):
            raise OutputError(f"{folder}: is inside the input {item}; choose an output folder outside it")
    if not folder.is_dir():
        return
    manifest = _read_manifest(folder)
    listed = manifest.get("files", {})
    legacy = not manifest and adopt is not None and adopt(folder)
    # a commit a killed run left half done: a file not renamed yet is in its staging folder, and the next
    # transaction's recovery puts it in place before anything else
    pending = manifest.get("pending")
    staged = folder / pending["staging"] if isinstance(pending, dict) and "staging" in pending else None
    for rel in names:
        target = folder / rel
        for item, r in resolved_inputs:
            if target.exists() and (target.resolve() == r or (item.is_file() and os.path.samefile(target, item))):
                raise OutputError(f"{target}: the output {rel} would overwrite the input {item}; choose another "
                                  "output folder")
        _check_parents(folder, rel)
        if not os.path.lexists(target):
            continue
        if rel in listed and (_is_own(target, listed[rel]) or (staged and _is_own(staged / rel, listed[rel]))):
            continue
        if legacy and _why_not_own(target).startswith("was not written"):
            continue
        raise OutputError(
            f"{target}: {_why_not_own(target)}; gyrolab replaces only the files its manifest ({MANIFEST}) lists "
            "unchanged: move it away or choose another output folder"
        )


def _check_parents(folder, rel):
    """Each folder between `folder` and `rel` must be a real folder (not a link) or not exist yet."""
    parent = folder
    for part in Path(rel).parts[:-1]:
        parent = parent / part
        if os.path.lexists(parent) and (parent.is_symlink() or not parent.is_dir()):
            raise OutputError(f"{parent}: is {'a symbolic link' if parent.is_symlink() else 'not a folder'}; "
                              "gyrolab writes only into real folders: move it away or choose another output folder")


class OutputFolder:
    """One transaction writing a set of files into an output folder (see the module docstring).

    ::

        with OutputFolder(out, writer="gyrolab characterize", inputs=[log]) as tx:
            tx.write_text("characterization.json", text)
            frame.to_csv(tx.path("allan.csv"))
        # here every file is in `out`, or (on an exception) none changed

    Parameters
    ----------
    folder : str or Path
        The output folder; created (with its parents) if missing.
    writer : str
        Who writes (recorded in the manifest), e.g. ``"gyrolab characterize"``.
    inputs : iterable of str or Path
        Files or folders the run reads: never overwritten, and the output
        folder may not lie inside an input folder.
    replace_all : bool
        Remove, on commit, the files of the previous set that the new set
        does not have (default True: the folder then holds exactly the new
        set, besides files gyrolab did not write, which are never touched).
    adopt : callable, optional
        See :func:`check_output_folder`.

    Attributes
    ----------
    folder : Path
    staging : Path
        Where the files are written until the commit.
    written : list of Path
        After the commit: the files, in `folder`.
    """

    def __init__(self, folder, *, writer, inputs=(), replace_all=True, adopt=None):
        self.folder = Path(folder)
        self.writer = writer
        self.inputs = tuple(inputs)
        self.replace_all = replace_all
        self.adopt = adopt
        self.staging = None
        self.written = []
        self._created = []
        self._staging_name = None  # kept after the cleanup, to name files in messages

    # -- the transaction ---------------------------------------------------

    def __enter__(self):
        check_output_folder(self.folder, inputs=self.inputs)
        missing = [p for p in [self.folder, *self.folder.parents] if not p.exists()]
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._created = missing[::-1]
            _recover(self.folder)
            self.staging = self.folder / f"{_STAGING_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
            self._staging_name = str(self.staging)
            self.staging.mkdir()
        except OSError as exc:
            self._cleanup()
            raise self._os_error(exc, "cannot create the output folder") from None
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                self.commit()
            except BaseException as err:
                self._cleanup()
                if isinstance(err, OSError):
                    raise self._os_error(err, "cannot write the outputs") from None
                raise
            return False
        self._cleanup()
        if isinstance(exc, OSError):
            raise self._os_error(exc, "cannot write the outputs") from None
        return False

    def path(self, rel):
        """Where to write the output `rel` (a new file in the staging folder; its folders are made)."""
        rel = self._rel(rel)
        p = self.staging / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_text(self, rel, text):
        """Write `text` (UTF-8) as the output `rel`; returns its staging path."""
        p = self.path(rel)
        p.write_text(text, encoding="utf-8")
        return p

    def write_bytes(self, rel, data):
        """Write `data` as the output `rel`; returns its staging path."""
        p = self.path(rel)
        p.write_bytes(data)
        return p

    def staged(self):
        """The outputs written so far, as relative names, sorted."""
        out = []
        for root, dirs, files in os.walk(self.staging):
            for f in files:
                out.append(Path(root, f).relative_to(self.staging).as_posix())
        return sorted(out)

    def commit(self):
        """Swap the staged files in; refuses (OutputError) before any change if one may not be replaced."""
        names = self.staged()
        check_output_folder(self.folder, names, inputs=self.inputs, adopt=self.adopt)
        old = _read_manifest(self.folder).get("files", {})
        files = {}
        for rel in names:
            p = self.staging / rel
            files[rel] = {"sha256": sha256_file(p), "bytes": p.stat().st_size}
        remove = []
        if self.replace_all:
            remove = [rel for rel, entry in old.items()
                      if rel not in files and _is_own(self.folder / rel, entry)]
        elif old:
            files = {**{rel: e for rel, e in old.items() if _is_own(self.folder / rel, e)}, **files}
        final = {"format": _FORMAT, "writer": self.writer, "files": files}
        journal = {**final, "pending": {"staging": self.staging.name, "remove": remove}}
        # both manifests are written before the swap: the swap itself is renames only, which do not
        # need space on the disk
        journal_tmp = self.staging / f".{MANIFEST}.journal"
        final_tmp = self.staging / f".{MANIFEST}.final"
        journal_tmp.write_text(json.dumps(journal, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        final_tmp.write_text(json.dumps(final, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        for rel in names:
            (self.folder / rel).parent.mkdir(parents=True, exist_ok=True)
        with deferred_signals():
            os.replace(journal_tmp, self.folder / MANIFEST)
            for rel in names:
                os.replace(self.staging / rel, self.folder / rel)
            for rel in remove:
                (self.folder / rel).unlink(missing_ok=True)
                _prune_empty(self.folder, Path(rel).parent)
            os.replace(final_tmp, self.folder / MANIFEST)
            shutil.rmtree(self.staging, ignore_errors=True)
            _COMMITTED.append(self.folder)  # before a signal held back is delivered: the new set is complete
        self.staging = None
        self.written = [self.folder / rel for rel in names]
        return self.written

    # -- helpers -------------------------------------------------------------

    def _rel(self, rel):
        rel = Path(rel)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts or rel.name == MANIFEST:
            raise ValueError(f"not a relative output name: {rel}")
        return rel

    def _cleanup(self):
        with deferred_signals():
            if self.staging is not None:
                shutil.rmtree(self.staging, ignore_errors=True)
                self.staging = None
            for p in reversed(self._created):  # folders this run made, if they stayed empty
                try:
                    p.rmdir()
                except OSError:
                    break

    def _os_error(self, exc, what):
        where = exc.filename
        if where is not None and self._staging_name is not None:
            where = str(where).replace(self._staging_name, str(self.folder))
        where = where if where is not None else self.folder
        if getattr(exc, "errno", None) == errno.ENOSPC:
            return OutputError(f"{where}: no space left on the device; free some space or choose another output "
                               "folder (previous outputs kept)")
        return OutputError(f"{where}: {what} ({exc.strerror or exc}); check the path and its permissions "
                           "(previous outputs kept)")


def _prune_empty(folder, rel_dir):
    """Remove the now empty folders of `rel_dir` under `folder` (never `folder` itself)."""
    while rel_dir.parts:
        try:
            (folder / rel_dir).rmdir()
        except OSError:
            return
        rel_dir = rel_dir.parent

"""Output folders written whole: checked before any work, filled as a temporary folder beside
the target (``.<name>.tmp-<pid>``) and renamed onto it once complete, so that a folder that
exists holds one run's files, all of them, and a failure mid-way leaves the old folder as it
was (docs/method.md §15)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Collection, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

__all__ = ["check_output_folder", "replaced_folder"]


def check_output_folder(path, *, what: str = "--out", owned: Collection[str] | None = None) -> Path:
    """The absolute folder `path`, after refusing (`OutputError`) one that cannot be written whole:
    an empty name, a file, the current folder or one holding it, a folder (or the place it goes)
    that cannot be written, and — with `owned`, the names a run writes — an existing folder
    holding anything else (it is replaced whole). Missing parent folders are created."""
    if path is None or not str(path).strip():
        raise OutputError(f"{what} is empty; give the folder to write into (e.g. {what} results)")
    out = Path(path).expanduser().absolute()
    if out.exists() and not out.is_dir():
        raise OutputError(f"{what} {path} is a file; give a folder (new, or one gaitjax wrote before)")
    here = Path.cwd().resolve()
    if out.resolve() == here or out.resolve() in here.parents:
        raise OutputError(f"{what} {path} is the current folder or holds it; give a folder inside it ({what} results)")
    above = next(p for p in out.parents if p.exists())
    if not above.is_dir():
        raise OutputError(f"{what} {path}: {above} is a file, not a folder; give a folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=f".{out.name}.probe-", dir=out.parent))
    except OSError as e:
        raise OutputError(
            f"{what} {path}: cannot write in {out.parent} ({e.strerror or e}); give a folder you can write"
        ) from None
    if out.is_dir():
        if not os.access(out, os.W_OK | os.X_OK):
            raise OutputError(f"{what} {path} is not writable; give a folder you can write")
        if owned is not None:
            foreign = sorted(p.name for p in out.iterdir() if p.name not in owned)
            if foreign:
                shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
                raise OutputError(
                    f"{what} {path} holds {shown}, which gaitjax did not write, and would be replaced whole; "
                    "give a new or empty folder"
                )
    return out


@contextmanager
def replaced_folder(path) -> Iterator[Path]:
    """A temporary folder beside `path` to write into; when the block ends without an error it
    replaces `path` (the old folder, if any, is moved aside and then removed), else it is removed
    and `path` is left as it was."""
    out = Path(path).absolute()
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)

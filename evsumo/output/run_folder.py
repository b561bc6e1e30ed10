"""Where a run's files go: checked before the run, written into a hidden staging folder beside
the target, and moved into place at the end (also after a failure, so results stay on disk).

An earlier run in the target is replaced only then, so a run that fails before it simulates
anything (a bad trip file) leaves the earlier run as it was. Only the files an earlier run's
manifest lists are removed (see :mod:`evsumo.output.manifest`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from evsumo.errors import EvsumoError
from evsumo.interrupt import signals_deferred
from evsumo.output import manifest
from evsumo.output.atomic import PART_MARK

#: the staging folder is ``.<target name><STAGING_MARK>XXXX`` beside the target
STAGING_MARK = ".evsumo-tmp-"


def check_output_dir(path: Path) -> None:
    """Raise :class:`EvsumoError` unless ``path`` is a folder, or one that can be made there."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise EvsumoError(f"output folder {path} is a file, not a folder")
        existing = path
        while not existing.exists():
            existing = existing.parent
        if not existing.is_dir():
            raise EvsumoError(f"output folder {path} is under {existing}, which is a file")
        if not os.access(existing, os.W_OK | os.X_OK):
            raise EvsumoError(f"output folder {path}: cannot write in {existing} "
                              "(permission denied)")
    except OSError as exc:
        raise EvsumoError(f"output folder {path}: {exc.strerror or exc}") from exc


def make_dir(path: Path) -> Path:
    """``path`` created (with its parents) after :func:`check_output_dir`; OS errors readable."""
    check_output_dir(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EvsumoError(f"cannot create output folder {path}: {exc.strerror or exc}") from exc
    return path


class StagedRun:
    """A run folder being written: ``path`` (staging) becomes ``target`` on :meth:`commit`.

    Made only after the checks: ``target`` is (or can be) a writable folder, and it holds no
    earlier run unless ``overwrite``. A ``fresh`` target is a name chosen to be new (the default
    run folder): if another run took it meanwhile, the run goes to ``<target>-2``, ``-3``, ...
    """

    def __init__(self, target: Path, overwrite: bool = False, fresh: bool = False):
        self.target = Path(target)
        self.overwrite = overwrite
        self.fresh = fresh
        check_output_dir(self.target)
        earlier = manifest.earlier_run(self.target)
        if earlier and not overwrite:
            names = ", ".join(earlier[:3]) + (", ..." if len(earlier) > 3 else "")
            raise EvsumoError(f"--out {self.target} already holds run files ({names}); choose "
                              "a new folder or pass --overwrite to replace that run")
        self._check_no_clash(earlier or [], manifest.RUN_FILES)
        where = self.target.resolve()  # `--out .` is staged beside the folder, not in it
        parent = make_dir(where.parent)
        try:
            self.path = Path(tempfile.mkdtemp(prefix=f".{where.name[:200]}{STAGING_MARK}",
                                              dir=parent))
        except OSError as exc:
            raise EvsumoError(f"cannot write in {parent}: {exc.strerror or exc}") from exc

    def _check_no_clash(self, earlier: list[str], names, then: str = "") -> None:
        """Refuse to replace a file of ``target`` that is not one of the earlier run's."""
        clash = [n for n in names if n not in earlier and (self.target / n).exists()]
        if clash:
            raise EvsumoError(f"{self.target / clash[0]} is not a file of an earlier evsumo run "
                              f"(no manifest lists it); move it away or choose another "
                              f"folder{then}")

    def located(self, text: str) -> str:
        """``text`` with the staging folder's path replaced by the target's."""
        return text.replace(str(self.path), str(self.target))

    def commit(self) -> Path:
        """Move the staged files into ``target`` (replacing an earlier run there); the target.

        The manifest goes in first and ``kpis.json`` last; Ctrl-C and SIGTERM wait meanwhile.
        """
        with signals_deferred():
            files = [f for f in manifest.files_in(self.path) if PART_MARK not in f]
            manifest.write_manifest(self.path, files)
            if self.fresh:
                base, n = self.target, 1
                while self.target.exists():
                    n += 1
                    self.target = base.with_name(f"{base.name}-{n}")
            if not self.target.exists():
                os.rename(self.path, self.target)
                return self.target
            earlier = manifest.earlier_run(self.target) or []
            if earlier and not self.overwrite:
                raise EvsumoError(f"{self.target} got another run's files while this one ran; "
                                  f"this run's files are in {self.path}")
            self._check_no_clash(earlier, files, f" (this run's files are in {self.path})")
            manifest.remove_run(self.target, earlier)
            for name in [manifest.MANIFEST, *sorted(files, key=lambda f: f == "kpis.json")]:
                dest = self.target / name
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(self.path / name, dest)  # a rename, or a copy onto a mount point
            shutil.rmtree(self.path, ignore_errors=True)
        return self.target

    def abandon(self) -> Path | None:
        """After a failure before anything was simulated: the target, or None if left alone.

        An earlier run in the target is kept and the staged files (scenario, SUMO's log) are
        dropped; with no earlier run there, staged files are moved in so a log can be read.
        """
        if manifest.files_in(self.path) and not manifest.earlier_run(self.target):
            return self.commit()
        self.discard()
        return None

    def discard(self) -> None:
        """Remove the staging folder and everything in it."""
        shutil.rmtree(self.path, ignore_errors=True)

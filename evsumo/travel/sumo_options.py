"""``sumo.extra_args``: SUMO options a scenario passes through, kept from writing outside the run.

Every SUMO 1.28 option that writes a file (``sumo --help``: the output options, the report
options ``--log``/``--message-log``/``--error-log``, the configuration savers and the device
outputs) may only name a file inside the run folder: a relative path, which evsumo puts in the
run folder. An absolute path, a path with ``..``, or an ``--output-prefix``/``--output-suffix``
with a folder in it is refused with an :class:`EvsumoError` naming the option. Options that
write no file pass as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path, PurePath

from evsumo.errors import EvsumoError

#: options that write a file but do not end in ``-output``/``.output`` (short names included).
_WRITES_FILE = frozenset({
    "--log", "-l", "--message-log", "--error-log", "--save-configuration", "-C",
    "--save-template", "--save-schema", "--save-state.files", "--save-state.prefix",
    "--netstate-dump", "--device.ssm.file", "--device.toc.file",
    "--pedestrian.jupedsim.wkt", "--pedestrian.jupedsim.py",
})
#: options that change the name of every output file.
_RENAMES_OUTPUTS = frozenset({"--output-prefix", "--output-suffix"})


def writes_file(option: str) -> bool:
    """Whether the SUMO command-line ``option`` names a file SUMO writes."""
    return option in _WRITES_FILE or option.endswith(("-output", ".output"))


def _split(args: Sequence[str]) -> list[tuple[str, str | None]]:
    """``args`` as (option, value) pairs; ``--opt=value`` and ``--opt value`` both work."""
    pairs: list[tuple[str, str | None]] = []
    i = 0
    while i < len(args):
        arg = args[i]
        if arg.startswith("-") and "=" in arg:
            option, value = arg.split("=", 1)
            pairs.append((option, value))
        elif arg.startswith("-") and i + 1 < len(args) and not args[i + 1].startswith("-"):
            pairs.append((arg, args[i + 1]))
            i += 1
        else:
            pairs.append((arg, None))
        i += 1
    return pairs


def _inside(value: str) -> bool:
    path = PurePath(value)
    return not path.is_absolute() and ".." not in path.parts and not value.startswith("~")


def check_extra_args(args: Sequence[str]) -> None:
    """Refuse a file-writing option of ``args`` whose file would be outside the run folder."""
    for option, value in _split(args):
        if writes_file(option):
            files = (value or "").split(",")
            bad = [f for f in files if not f or not _inside(f)]
            if bad:
                stem = option.lstrip("-").removesuffix("-output").removesuffix(".output")
                raise EvsumoError(
                    f"sumo.extra_args: {option} {value or '(no file)'} would write outside the "
                    f"run folder; give a file name relative to the run folder "
                    f"(e.g. {option} sumo_{stem.replace('.', '_').replace('-', '_')}.xml)")
        elif option in _RENAMES_OUTPUTS and value and ("/" in value or "\\" in value):
            raise EvsumoError(f"sumo.extra_args: {option} {value} would move SUMO's outputs out "
                              f"of the run folder; it may not contain a folder")


def in_run_folder(args: Sequence[str], out_dir: Path) -> list[str]:
    """``args`` with the files of file-writing options placed in ``out_dir``."""
    out: list[str] = []
    for option, value in _split(args):
        if value is not None and writes_file(option):
            value = ",".join(str(out_dir / f) for f in value.split(","))
        out += [option] if value is None else [option, value]
    return out


def option_names(args: Sequence[str]) -> set[str]:
    """The option names in ``args``."""
    return {option for option, _ in _split(args) if option.startswith("-")}


def option_value(args: Sequence[str], option: str) -> str | None:
    """The value ``args`` give ``option`` (the last one), or None."""
    found = None
    for name, value in _split(args):
        if name == option:
            found = value
    return found


def drop_options(args: Sequence[str], names: set[str]) -> list[str]:
    """``args`` without the options in ``names`` (and their values)."""
    out: list[str] = []
    for option, value in _split(args):
        if option not in names:
            out += [option] if value is None else [option, value]
    return out

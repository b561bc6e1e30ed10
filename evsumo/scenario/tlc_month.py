"""The ``demand.tlc_month`` value: a month of the TLC's trip records, ``KIND:YYYY-MM``."""

from __future__ import annotations

import re

from evsumo.errors import EvsumoError

#: services whose monthly files :func:`evsumo.demand.tlc.load_tlc` reads
KINDS = ("yellow", "green")


def parse_month(text: str) -> tuple[str, str]:
    """``"yellow:2024-05"`` as ``("yellow", "2024-05")``; EvsumoError naming the format."""
    match = re.fullmatch(r"\s*([a-z]+)\s*:\s*(\d{4})-(\d{2})\s*", text)
    if not match or match.group(1) not in KINDS or not 1 <= int(match.group(3)) <= 12:
        raise EvsumoError(f"TLC month {text!r}: expected KIND:YYYY-MM with KIND one of "
                          f"{', '.join(KINDS)}, e.g. yellow:2024-05")
    return match.group(1), f"{match.group(2)}-{match.group(3)}"

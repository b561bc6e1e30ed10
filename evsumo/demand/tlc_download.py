"""Monthly TLC trip-record files, downloaded from the TLC's public site into a local cache.

The TLC publishes one Parquet file per month and service at
``https://d37ci6vzurychx.cloudfront.net/trip-data/<kind>_tripdata_<YYYY-MM>.parquet``
(``$EVSUMO_TLC_URL`` or ``base_url`` replace the part before the file name). Files go to
``$EVSUMO_CACHE/tlc`` (default ``~/.cache/evsumo/tlc``) with ``<file>.sha256`` beside them
(``sha256sum -c`` format). A download is written to a temporary file in the cache folder and
moved into place only once its length matches ``Content-Length`` and it reads as a Parquet file
with the TLC columns, so a broken transfer never leaves a file that looks cached.
"""

from __future__ import annotations

import hashlib
import http.client
import os
import sys
import tempfile
import urllib.error
import urllib.request
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from evsumo import paths
from evsumo.demand.tlc import check_columns
from evsumo.errors import EvsumoError
from evsumo.paths import CACHE_ENV
from evsumo.scenario.tlc_month import parse_month

BASE_URL = "https://d37ci6vzurychx.cloudfront.net/trip-data"
BASE_URL_ENV = "EVSUMO_TLC_URL"
TIMEOUT_S = 60.0
_CHUNK = 1 << 20


def cache_dir() -> Path:
    """Where downloaded TLC files are kept: ``$EVSUMO_CACHE/tlc`` or ``~/.cache/evsumo/tlc``."""
    return paths.cache_dir("tlc")


def file_name(kind: str, month: str) -> str:
    """The TLC's name of a monthly file, e.g. ``yellow_tripdata_2024-05.parquet``."""
    return f"{kind}_tripdata_{month}.parquet"


def cached_month(text: str) -> Path:
    """Where the month ``"KIND:YYYY-MM"`` is (or will be) cached."""
    return cache_dir() / file_name(*parse_month(text))


def month_url(kind: str, month: str, base_url: str | None = None) -> str:
    """The download address of a monthly file."""
    base = base_url or os.environ.get(BASE_URL_ENV) or BASE_URL
    return f"{base.rstrip('/')}/{file_name(kind, month)}"


def _sha256_file(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def verified(path: Path) -> bool:
    """Whether ``path`` is a complete cached download: its ``.sha256`` matches its content."""
    try:
        recorded = _sha256_file(path).read_text().split()[0]
    except (OSError, IndexError):
        return False
    return path.is_file() and _sha256(path) == recorded


def _check_parquet(path: Path, url: str) -> None:
    """EvsumoError unless the downloaded file is a Parquet file (footer, schema) of TLC trips."""
    try:
        names = pq.read_schema(path).names
    except (OSError, pa.ArrowException) as exc:
        raise EvsumoError(f"{url}: the download is not a readable Parquet file ({exc})") from None
    check_columns(Path(url.rsplit("/", 1)[-1]), names)


def _fetch(url: str, part: Path, progress: bool) -> str:
    """Stream ``url`` into ``part``; return its SHA-256. EvsumoError on any failure."""
    try:
        response = urllib.request.urlopen(url, timeout=TIMEOUT_S)
    except urllib.error.HTTPError as exc:
        hint = (" (the TLC publishes a month about two months after it ends; check the kind "
                "and month)" if exc.code == 404 else "")
        raise EvsumoError(f"cannot download {url}: HTTP {exc.code} {exc.reason}{hint}") from None
    except (urllib.error.URLError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise EvsumoError(f"cannot download {url}: {reason} (offline?)") from None
    digest = hashlib.sha256()
    size = 0
    with response, part.open("wb") as out:
        length = response.headers.get("Content-Length")
        expected = int(length) if length and length.isdigit() else None
        bar = tqdm(total=expected, unit="B", unit_scale=True, unit_divisor=1024,
                   desc=url.rsplit("/", 1)[-1], file=sys.stderr, disable=not progress)
        try:
            while chunk := response.read(_CHUNK):
                out.write(chunk)
                digest.update(chunk)
                size += len(chunk)
                bar.update(len(chunk))
        except (OSError, http.client.HTTPException) as exc:
            raise EvsumoError(f"download of {url} broke off after {size:,} bytes "
                              f"({type(exc).__name__}: {exc})") from None
        finally:
            bar.close()
    if expected is not None and size != expected:
        raise EvsumoError(f"download of {url} broke off: got {size:,} of {expected:,} bytes "
                          "(Content-Length)")
    return digest.hexdigest()


def download_month(kind: str, month: str, *, base_url: str | None = None,
                   progress: bool = True, force: bool = False) -> tuple[Path, bool]:
    """The cached monthly file, downloaded first unless verified in the cache.

    Returns ``(path, downloaded)``. Nothing is left in the cache when the download fails.
    """
    kind, month = parse_month(f"{kind}:{month}")
    folder = cache_dir()
    target = folder / file_name(kind, month)
    if not force and verified(target):
        return target, False
    url = month_url(kind, month, base_url)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle, name = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".part")
    except OSError as exc:
        raise EvsumoError(f"cannot write the TLC cache {folder} ({exc}); set {CACHE_ENV}") \
            from None
    os.close(handle)
    part = Path(name)
    try:
        sha = _fetch(url, part, progress)
        _check_parquet(part, url)
        _sha256_file(target).unlink(missing_ok=True)
        os.replace(part, target)
        _sha256_file(target).write_text(f"{sha}  {target.name}\n")
    finally:
        part.unlink(missing_ok=True)
    return target, True


def month_file(text: str, progress: bool = True) -> Path:
    """The file of ``demand.tlc_month`` (``"KIND:YYYY-MM"``), downloaded when not cached."""
    kind, month = parse_month(text)
    try:
        return download_month(kind, month, progress=progress)[0]
    except EvsumoError as exc:
        raise EvsumoError(f"demand.tlc_month {text!r} is not in the cache "
                          f"({cache_dir() / file_name(kind, month)}) and could not be "
                          f"downloaded: {exc}. Where there is internet, run `evsumo data tlc "
                          f"--download {kind} {month}` and copy the file and its .sha256 "
                          f"there, or set {CACHE_ENV}") from None

"""`evsumo data tlc --download` and `demand.tlc_month`, against a local HTTP server (no internet).

The server on 127.0.0.1 serves a small Parquet file in the TLC's schema made here, a download
that breaks off mid-body, one whose Content-Length is shorter than the file, an HTML page, and
404 for everything else.
"""

from __future__ import annotations

import hashlib
import http.server
import io
import json
import socket
import threading
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evsumo.cli.main import main
from evsumo.demand.tlc_download import BASE_URL_ENV, CACHE_ENV, cached_month, parse_month
from evsumo.errors import EvsumoError
from evsumo.scenario import load_scenario

MANHATTAN_ZONES = [161, 162, 163, 164, 170, 186, 230, 234, 236, 237]


def tlc_sample(n: int = 400, seed: int = 0) -> bytes:
    """A month file in the official yellow schema: ``n`` Manhattan trips on 2024-05-01."""
    rng = np.random.default_rng(seed)
    pickup = pd.Timestamp("2024-05-01") + pd.to_timedelta(np.sort(rng.uniform(0, 7200, n)), "s")
    duration = pd.to_timedelta(rng.uniform(300, 1500, n), "s")
    frame = pd.DataFrame({
        "VendorID": np.ones(n, dtype=np.int32),
        "tpep_pickup_datetime": pickup.astype("datetime64[us]"),
        "tpep_dropoff_datetime": (pickup + duration).astype("datetime64[us]"),
        "passenger_count": np.ones(n),
        "trip_distance": rng.uniform(0.5, 4.0, n),
        "PULocationID": rng.choice(MANHATTAN_ZONES, n).astype(np.int32),
        "DOLocationID": rng.choice(MANHATTAN_ZONES, n).astype(np.int32),
        "fare_amount": rng.uniform(5, 30, n),
    })
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    return buffer.getvalue()


class TlcServer:
    """A threaded HTTP server on 127.0.0.1; ``routes`` maps a path to (behaviour, body)."""

    def __init__(self, routes: dict[str, tuple[str, bytes]]):
        self.routes = routes
        self.requests: list[str] = []
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                server.requests.append(self.path)
                how, body = server.routes.get(self.path, ("404", b""))
                if how == "404":
                    self.send_error(404, "Not Found")
                    return
                self.send_response(200)
                content_type = "text/html" if how == "html" else "application/octet-stream"
                self.send_header("Content-Type", content_type)
                length = len(body) // 2 if how == "short" else len(body)
                self.send_header("Content-Length", str(length))
                self.end_headers()
                if how == "cut":  # the connection closes mid-body
                    self.wfile.write(body[: len(body) // 2])
                    self.close_connection = True
                else:
                    self.wfile.write(body[:length])

            def log_message(self, *args):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/trip-data"
        self.thread = threading.Thread(target=self.httpd.serve_forever,
                                       kwargs={"poll_interval": 0.05}, daemon=True)

    def __enter__(self) -> TlcServer:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


SAMPLE = tlc_sample()


@pytest.fixture
def server():
    routes = {
        "/trip-data/yellow_tripdata_2024-05.parquet": ("ok", SAMPLE),
        "/trip-data/yellow_tripdata_2024-06.parquet": ("cut", SAMPLE),
        "/trip-data/yellow_tripdata_2024-07.parquet": ("short", SAMPLE),
        "/trip-data/yellow_tripdata_2024-08.parquet": ("html", b"<html>sign in</html>" * 50),
    }
    with TlcServer(routes) as srv:
        yield srv


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.delenv(BASE_URL_ENV, raising=False)
    return tmp_path / "cache" / "tlc"


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_download_fills_the_cache_with_a_checked_file(server, cache, capsys):
    argv = ["data", "tlc", "--download", "yellow", "2024-05", "--base-url", server.url]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    path = cache / "yellow_tripdata_2024-05.parquet"
    assert path.read_bytes() == SAMPLE
    digest = hashlib.sha256(SAMPLE).hexdigest()
    assert (cache / "yellow_tripdata_2024-05.parquet.sha256").read_text() == (
        f"{digest}  yellow_tripdata_2024-05.parquet\n")
    assert f"downloaded: {path}" in out and f"{len(SAMPLE):,} bytes" in out
    assert "yellow_tripdata_2024-05.parquet" in err and "100%" in err  # tqdm on stderr
    assert sorted(p.name for p in cache.iterdir()) == [
        "yellow_tripdata_2024-05.parquet", "yellow_tripdata_2024-05.parquet.sha256"]
    assert main(argv) == 0  # cached and verified: no second request
    assert "in the cache" in capsys.readouterr().out
    assert len(server.requests) == 1
    path.write_bytes(SAMPLE[:-1] + b"\0")  # a cached file whose content no longer matches
    assert main(argv) == 0 and path.read_bytes() == SAMPLE and len(server.requests) == 2


@pytest.mark.parametrize("month, message", [
    ("2024-06", "broke off: got"),                   # connection closed mid-body
    ("2024-07", "not a readable Parquet file"),      # Content-Length shorter than the file
    ("2024-08", "not a readable Parquet file"),      # an HTML page instead of the file
])
def test_broken_download_leaves_nothing_in_the_cache(server, cache, capsys, month, message):
    assert main(["data", "tlc", "--download", "yellow", month, "--base-url", server.url]) == 2
    err = capsys.readouterr().err
    assert message in err and f"yellow_tripdata_{month}.parquet" in err
    assert "Traceback" not in err
    assert list(cache.iterdir()) == []


def test_a_parquet_without_the_tlc_columns_is_rejected(server, cache, capsys):
    buffer = io.BytesIO()
    pd.DataFrame({"a": [1, 2]}).to_parquet(buffer)
    server.routes["/trip-data/green_tripdata_2024-05.parquet"] = ("ok", buffer.getvalue())
    assert main(["data", "tlc", "--download", "green", "2024-05", "--base-url", server.url]) == 2
    assert "not a TLC trip file" in capsys.readouterr().err
    assert list(cache.iterdir()) == []


def test_404_and_offline_are_clear_exit_2_errors(server, cache, capsys, monkeypatch):
    assert main(["data", "tlc", "--download", "yellow", "2030-01", "--base-url", server.url]) == 2
    err = capsys.readouterr().err
    assert err.startswith("evsumo: error: cannot download ")
    assert "yellow_tripdata_2030-01.parquet: HTTP 404" in err and "Traceback" not in err
    monkeypatch.setenv(BASE_URL_ENV, f"http://127.0.0.1:{_closed_port()}/trip-data")
    assert main(["data", "tlc", "--download", "yellow", "2024-05"]) == 2
    assert "(offline?)" in capsys.readouterr().err
    assert not cache.exists() or list(cache.iterdir()) == []
    assert main(["data", "tlc", "--download", "taxi", "2024-05"]) == 2
    assert "KIND:YYYY-MM" in capsys.readouterr().err


def test_tlc_month_parsing_and_cache_path(cache):
    assert parse_month("yellow:2024-05") == ("yellow", "2024-05")
    assert cached_month("green:2023-12") == cache / "green_tripdata_2023-12.parquet"
    for bad in ("yellow:2024-13", "yellow-2024-05", "fhv:2024-05", "yellow:24-05"):
        with pytest.raises(EvsumoError, match="KIND:YYYY-MM"):
            parse_month(bad)
    with pytest.raises(EvsumoError, match="scenario key demand.tlc_month"):
        load_scenario(None, ['demand.source="tlc"', 'demand.tlc_month="yellow:2024-5"'])


SCENARIO = """\
name = "month"
start = 2024-05-01T00:00:00
duration_h = 1.0
[fleet]
size = 30
[chargers]
count = 4
[demand]
source = "tlc"
tlc_month = "yellow:2024-05"
[output]
plots = false
progress = false
"""


@pytest.mark.data
def test_scenario_tlc_month_downloads_once_then_runs_offline(data_dir, server, cache, tmp_path,
                                                            monkeypatch, capsys):
    scenario = tmp_path / "month.toml"
    scenario.write_text(SCENARIO)
    monkeypatch.setenv(BASE_URL_ENV, server.url)
    assert main(["run", str(scenario), "--out", str(tmp_path / "a")]) == 0
    assert server.requests == ["/trip-data/yellow_tripdata_2024-05.parquet"]
    kpis = json.loads((tmp_path / "a" / "kpis.json").read_text())
    pickups = pd.read_parquet(cache / "yellow_tripdata_2024-05.parquet")["tpep_pickup_datetime"]
    assert kpis["requests"] == int((pickups < pd.Timestamp("2024-05-01 01:00")).sum())
    monkeypatch.setenv(BASE_URL_ENV, f"http://127.0.0.1:{_closed_port()}/trip-data")  # offline
    assert main(["run", str(scenario), "--out", str(tmp_path / "b")]) == 0  # from the cache
    assert json.loads((tmp_path / "b" / "kpis.json").read_text())["requests"] == kpis["requests"]
    capsys.readouterr()
    assert main(["run", str(scenario), "--out", str(tmp_path / "c"),
                 "--set", 'demand.tlc_month="yellow:2024-06"']) == 2
    err = capsys.readouterr().err
    assert "demand.tlc_month 'yellow:2024-06' is not in the cache" in err
    assert "evsumo data tlc --download yellow 2024-06" in err and "(offline?)" in err


@pytest.mark.data
def test_a_batch_run_that_downloads_its_month_is_reused_next_time(data_dir, server, cache,
                                                                  tmp_path, monkeypatch, capsys):
    scenario = tmp_path / "month.toml"
    scenario.write_text(SCENARIO)
    monkeypatch.setenv(BASE_URL_ENV, server.url)
    argv = ["batch", str(scenario), "--jobs", "1", "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    assert "] month  ok  " in capsys.readouterr().err
    marker = json.loads((tmp_path / "out" / "month" / "done").read_text())
    assert marker["inputs"]["demand.tlc_month"] == {  # absent before the run, hashed after it
        "path": str(cache / "yellow_tripdata_2024-05.parquet"),
        "sha256": hashlib.sha256(SAMPLE).hexdigest()}
    assert main(argv) == 0
    assert "] month  done earlier  " in capsys.readouterr().err
    assert len(server.requests) == 1

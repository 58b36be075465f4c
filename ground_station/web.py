"""The live web page of a run (``--web HOST:PORT``): message adapter and server.

Beside the runner, like the mirror: the ground station's state machine knows
nothing of it. After each runner pass (and so after each planning step) the
runner hands :meth:`WebFeed.update` the station it already has, with the host
time it already read; the feed turns the station's state into JSON-ready
messages (the pure functions of :mod:`ground_station.webstate`), at most ``rate_hz`` times a second
however fast the run goes, and hands them to :class:`WebServer`, an aiohttp
application on its own thread and event loop that serves the page in
``ground_station/web/`` and pushes the messages over a WebSocket. A client that
draws slowly skips snapshots, never steps: each message carries every step the
client has not had yet, so a page opened late gets the whole run so far; and
each client gets the cost curves it selected (:func:`parse_select`), the page
only the one it shows. What is only drawn is rounded to what a screen shows.

The message stream (schema :data:`SCHEMA`, every field and unit) is described in
``docs/web.md``. aiohttp is imported only when a server starts.
"""

from __future__ import annotations

import asyncio
import errno
import ipaddress
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ground_station.webstate import (
    Json,
    end_message,
    parse_select,
    select_costs,
    state_message,
    step_entry,
)
from muav_core.report import StepRecord

if TYPE_CHECKING:
    from ground_station.loop import GroundStation
    from muav_core.mavlink.transport import Link

DEFAULT_HOST = "127.0.0.1"
DEFAULT_RATE_HZ = 4.0
STATIC_DIR = Path(__file__).resolve().parent / "web"

# ---------------------------------------------------------------------------- parsing
def parse_web_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` (host 127.0.0.1); ``[v6]:PORT`` for IPv6.

    Raises ``ValueError`` with a one-line reason. The host must be an IP address
    or ``localhost``: the page is for a field laptop, and a name that resolves
    to something else is better written as the address meant.
    """
    s = text.strip()
    if s.startswith("["):
        host, sep, port_s = s[1:].partition("]:")
        if not sep:
            raise ValueError(f"expected [IPV6]:PORT, got {text!r}")
    elif ":" in s:
        host, _, port_s = s.rpartition(":")
    else:
        host, port_s = "", s
    host = host or DEFAULT_HOST
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"expected HOST:PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port must be in 0..65535, got {port}")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise ValueError(f"host must be an IP address or localhost, got {host!r}") from None
    return host, port


def web_address(text: str) -> tuple[str, int]:
    """argparse type of ``--web``."""
    import argparse

    try:
        return parse_web_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


# ---------------------------------------------------------------------------- the feed
class WebFeed:
    """Turns the station's state into messages at most ``rate_hz`` times a host second.

    Parameters
    ----------
    server : WebServer or None
        Where messages go; None keeps them in :attr:`sent` (tests).
    links : sequence of Link
    rate_hz : float
        Snapshots per host second, whatever the run's speed-up and team size.
    """

    def __init__(
        self, server: WebServer | None, links: Sequence[Link], rate_hz: float = DEFAULT_RATE_HZ
    ) -> None:
        self.server = server
        self.links = list(links)
        self.period_s = 1.0 / rate_hz
        self.sent: list[tuple[Json, list[Json]]] = []
        self._last_s = -math.inf
        self._n = 0
        self._last_seen: dict[int, tuple[int, StepRecord, int]] = {}
        self._packets: dict[int, int] = {}
        self._packets_s = -math.inf

    def update(self, station: GroundStation, host_s: float) -> None:
        """Called by the runner after every pass; publishes when one is due (cheap otherwise)."""
        if host_s - self._last_s >= self.period_s:
            self.publish(station, host_s)

    def publish(self, station: GroundStation, host_s: float) -> None:
        """Build and hand over a snapshot with the steps not sent yet."""
        snap, steps = self._build(station, host_s)
        if self.server is not None:
            self.server.publish(snap, steps)
        else:
            self.sent.append((snap, steps))

    def _build(self, station: GroundStation, host_s: float) -> tuple[Json, list[Json]]:
        self._last_s = host_s
        recs = station.records
        steps = []
        for k in range(self._n, len(recs)):
            rec = recs[k]
            steps.append(step_entry(k, rec))
            for j, sysid in enumerate(rec.receiver_ids):
                self._last_seen[int(sysid)] = (k, rec, j)
        self._n = len(recs)
        rates = self._rates(station, host_s)
        return state_message(station, self.links, rates, self._last_seen), steps

    def _rates(self, station: GroundStation, host_s: float) -> dict[int, float]:
        now = {s: a.packets for s, a in station.team.aircraft.items()}
        dt = host_s - self._packets_s
        rates = {}
        if math.isfinite(dt) and dt > 0:
            rates = {s: (n - self._packets.get(s, 0)) / dt for s, n in now.items()}
        self._packets, self._packets_s = now, host_s
        return rates

    def finish(self, station: GroundStation, host_s: float, reason: str) -> None:
        """The final snapshot and the end message; then the server stops."""
        snap, steps = self._build(station, host_s)
        if self.server is not None:
            self.server.finish(reason, snap, steps)
            self.server.close()
        else:
            self.sent.append((snap, steps))


def replay_pacer(
    feed: WebFeed,
    speed: float,
    sleep: Callable[[float], None] = time.sleep,
    monotonic: Callable[[], float] = time.monotonic,
) -> Callable[[int, GroundStation], None]:
    """A ``check(..., before_record=...)`` hook: the tlog's timing / ``speed``, fed to the page.

    Called before each logged record with its tlog time [us]: waits until the
    record is due (its time into the log over ``speed`` after the first), then
    lets the feed publish what the station has so far.
    """
    t0_us: list[int] = []
    start = [0.0]

    def before(t_us: int, station: GroundStation) -> None:
        if not t0_us:
            t0_us.append(t_us)
            start[0] = monotonic()
        due = start[0] + (t_us - t0_us[0]) / 1e6 / speed
        wait = due - monotonic()
        if wait > 0:
            # Sleep in slices so the page keeps its rate across a long gap in the log.
            while wait > 0:
                sleep(min(wait, feed.period_s))
                feed.update(station, monotonic())
                wait = due - monotonic()
        feed.update(station, monotonic())

    return before


# ---------------------------------------------------------------------------- the server
class WebError(OSError):
    """The web server could not start (bad address, port in use)."""


class WebServer:
    """aiohttp on its own thread: ``GET /`` the page, ``GET /ws`` the message stream.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port; :attr:`port` says which).
    hello : dict
        The :func:`hello_message` every client gets first.
    """

    def __init__(self, host: str, port: int, hello: Json) -> None:
        self.host = host
        self.port = port
        self.hello = hello
        self._loop = asyncio.new_event_loop()
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._steps: list[Json] = []
        self._snapshot: Json | None = None
        self._seq = 0  # snapshots published so far
        self._ended: str | None = None
        self._wakeups: dict[Any, asyncio.Event] = {}
        self._runner: Any = None
        self._stop: asyncio.Event | None = None

    @property
    def url(self) -> str:
        """The page's address."""
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}/"

    def start(self, timeout_s: float = 10.0) -> None:
        """Bind and serve; raises :class:`WebError` with one line when it cannot."""
        self._thread = threading.Thread(target=self._serve, name="muav-web", daemon=True)
        self._thread.start()
        if not self._started.wait(timeout_s):
            raise WebError(f"{self.host}:{self.port}: the web server did not start")
        if self._error is not None:
            err = self._error
            code = err.errno if isinstance(err, OSError) else None
            if code == errno.EADDRINUSE:
                why = "port already in use"
            elif code == errno.EADDRNOTAVAIL:
                why = "not an address of this host"
            elif code == errno.EACCES:
                why = "permission denied (ports below 1024 need privileges)"
            else:
                why = " ".join(str(err).split()) or type(err).__name__
            raise WebError(f"{self.host}:{self.port}: cannot listen: {why}")

    def _serve(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._setup())
        except BaseException as exc:  # reported to start(), in the caller's thread
            self._error = exc
            self._started.set()
            return
        self._started.set()
        try:
            assert self._stop is not None
            self._loop.run_until_complete(self._stop.wait())
            self._loop.run_until_complete(self._runner.cleanup())
        finally:
            self._loop.close()

    async def _setup(self) -> None:
        from aiohttp import web

        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_static("/static/", STATIC_DIR)
        self._stop = asyncio.Event()
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        try:
            await site.start()
        except BaseException:
            await self._runner.cleanup()
            raise
        server = getattr(site, "_server", None)
        if self.port == 0 and server is not None and server.sockets:
            self.port = int(server.sockets[0].getsockname()[1])

    async def _index(self, request: Any) -> Any:
        from aiohttp import web

        return web.FileResponse(STATIC_DIR / "index.html",
                                headers={"Cache-Control": "no-store"})  # fmt: skip

    async def _ws(self, request: Any) -> Any:
        from aiohttp import WSMsgType, web

        ws = web.WebSocketResponse(heartbeat=None)
        await ws.prepare(request)
        wake = asyncio.Event()
        self._wakeups[ws] = wake
        # The client's selection of cost curves (None: all) and whether it changed.
        view: dict[str, Any] = {"cost_sysids": None, "changed": False}

        async def drain() -> None:  # the client's selections and its close frame
            async for msg in ws:
                if msg.type == WSMsgType.ERROR:
                    break
                if msg.type == WSMsgType.TEXT:
                    try:
                        view["cost_sysids"] = parse_select(msg.data)
                    except ValueError:  # json.JSONDecodeError is one
                        continue
                    view["changed"] = True
                    wake.set()
            wake.set()

        reader = asyncio.ensure_future(drain())
        sent = 0
        seq = 0
        try:
            await ws.send_str(json.dumps(self.hello, allow_nan=False))
            if self._snapshot is not None or self._ended is not None:
                wake.set()
            while not ws.closed:
                await wake.wait()
                wake.clear()
                if ws.closed:
                    break
                # A new snapshot, or the latest again with the curves just selected.
                if self._snapshot is not None and (self._seq != seq or view["changed"]):
                    seq = self._seq
                    view["changed"] = False
                    # The last snapshot carries every curve: the page can still switch.
                    want = None if self._ended is not None else view["cost_sysids"]
                    msg = select_costs(self._snapshot, want)
                    msg["first_k"] = sent
                    msg["steps"] = self._steps[sent:]
                    msg["sent_unix_ms"] = time.time() * 1e3
                    sent = len(self._steps)
                    await ws.send_str(json.dumps(msg, allow_nan=False, separators=(",", ":")))
                if self._ended is not None:
                    await ws.send_str(json.dumps(end_message(self._ended)))
                    await ws.close()
                    break
        except (ConnectionError, RuntimeError):
            pass  # the client went away mid-send
        finally:
            self._wakeups.pop(ws, None)
            reader.cancel()
        return ws

    def _on_publish(self, snapshot: Json, steps: list[Json]) -> None:
        self._steps.extend(steps)
        self._snapshot = snapshot
        self._seq += 1
        for ev in self._wakeups.values():
            ev.set()

    def _on_finish(self, reason: str, snapshot: Json | None, steps: list[Json]) -> None:
        if snapshot is not None:
            self._steps.extend(steps)
            self._snapshot = snapshot
            self._seq += 1
        self._ended = reason
        for ev in self._wakeups.values():
            ev.set()

    def publish(self, snapshot: Json, steps: list[Json]) -> None:
        """Hand a snapshot and new steps to the server thread (thread-safe, no waiting)."""
        if not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._on_publish, snapshot, steps)

    def finish(self, reason: str, snapshot: Json | None = None, steps: Sequence[Json] = ()) -> None:
        """Tell every client the run is over, after a last snapshot (with every cost curve)."""
        if not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._on_finish, reason, snapshot, list(steps))

    @property
    def clients(self) -> int:
        """Pages connected now."""
        return len(self._wakeups)

    def close(self, linger_s: float = 1.0) -> None:
        """Stop serving, after up to ``linger_s`` for the clients to get the end message."""
        if self._thread is None or self._stop is None:
            return
        deadline = time.monotonic() + linger_s
        while self._wakeups and time.monotonic() < deadline:
            time.sleep(0.02)
        stop = self._stop
        if not self._loop.is_closed():
            self._loop.call_soon_threadsafe(stop.set)
        self._thread.join(5.0)


def open_web(
    address: tuple[str, int], hello: Json, cmd: str, announce: bool = True
) -> WebServer:
    """Start the page's server up front; a failure is ``--web``'s error (exit 2)."""
    import sys

    from muav_core.cliargs import ArgError

    host, port = address
    try:
        import aiohttp  # noqa: F401
    except ImportError:
        raise ArgError("argument --web: needs the aiohttp package (pip install aiohttp)") from None
    server = WebServer(host, port, hello)
    try:
        server.start()
    except WebError as exc:
        raise ArgError(f"argument --web: {exc}") from None
    if announce:
        print(f"muav {cmd}: live page at {server.url}", file=sys.stderr, flush=True)
    return server

"""An emulated telemetry radio pair: two pseudo-terminals joined at a radio's byte rate.

``python -m sim_vehicles.radiolink --baud 57600`` opens two pseudo-terminal
pairs and relays bytes between them in both directions, each direction
limited to what an 8N1 serial line at that baud carries (57600 baud: 5760
bytes/s), with a small transmit buffer per direction: bytes that arrive while
the buffer is full are dropped, as a radio drops what its air rate cannot
carry. It prints the two device paths; give one to the aircraft side
(``muav vehicles --gcs serial:DEV_A:57600``) and the other to the ground
station (``muav gcs --vehicle serial:DEV_B:57600``). ``--link-a`` /
``--link-b`` also make stable symlinks to them.

A pseudo-terminal ignores its baud rate (it moves bytes as fast as they are
written), so this relay is what enforces the radio's throughput. At vehicle
speed-up S the fleet sends S times its bytes per wall second: ``--scale S``
multiplies the byte rate so that the budget per *vehicle* second stays the
radio's (say so when quoting results).

This is a throughput model only: no air framing, no packet loss from noise,
no latency beyond the serialisation time of what is queued.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import sys
import threading
import time
import tty
from dataclasses import dataclass, field

from muav_core.mavlink.serial_link import line_bytes_per_s


@dataclass
class Direction:
    """One direction of the radio: a transmit buffer drained at the byte rate.

    Attributes
    ----------
    bytes_in, bytes_out, bytes_dropped : int
        Bytes read from the sender, delivered to the receiver, dropped (buffer full).
    drop_runs : int
        Separate overflow episodes (each can cut at most the frames at its two ends).
    peak_buffer_bytes : int
        Highest buffer fill seen.
    """

    src_fd: int
    dst_fd: int
    buffer: bytearray = field(default_factory=bytearray)
    bytes_in: int = 0
    bytes_out: int = 0
    bytes_dropped: int = 0
    drop_runs: int = 0
    peak_buffer_bytes: int = 0
    _dropping: bool = False
    _credit: float = 0.0


class RadioLink:
    """Two pseudo-terminal pairs relayed at ``byte_rate_Bps`` each way (module docstring).

    Parameters
    ----------
    baud : int
        Serial line rate whose 8N1 byte rate is enforced (57600 -> 5760 B/s).
    buffer_bytes : int
        Transmit buffer per direction; what does not fit is dropped.
    scale : float
        Multiplies the byte rate (a vehicle speed-up, see the module docstring).
    """

    def __init__(self, baud: int = 57600, buffer_bytes: int = 2048, scale: float = 1.0) -> None:
        if baud <= 0 or buffer_bytes <= 0 or scale <= 0:
            raise ValueError("baud, buffer_bytes and scale must be positive")
        self.byte_rate_Bps = line_bytes_per_s(baud) * scale
        self.buffer_bytes = buffer_bytes
        self._fds: list[int] = []
        ma, sa = os.openpty()
        mb, sb = os.openpty()
        self._fds = [ma, sa, mb, sb]
        for fd in (sa, sb):  # raw before anyone opens them: no echo, no CR/LF translation
            tty.setraw(fd)
        for fd in (ma, mb):
            os.set_blocking(fd, False)
        self.device_a = os.ttyname(sa)
        self.device_b = os.ttyname(sb)
        self.a_to_b = Direction(ma, mb)
        self.b_to_a = Direction(mb, ma)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._links: list[str] = []

    def symlink(self, a: str | None, b: str | None) -> None:
        """Make (replace) symlinks ``a`` -> device A and ``b`` -> device B."""
        for path, dev in ((a, self.device_a), (b, self.device_b)):
            if path:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(path)
                os.symlink(dev, path)
                self._links.append(path)

    def start(self) -> RadioLink:
        self._thread = threading.Thread(target=self.run, name="radiolink", daemon=True)
        self._thread.start()
        return self

    def run(self) -> None:
        """Relay until :meth:`stop` (the thread's body; call it directly to block)."""
        dirs = (self.a_to_b, self.b_to_a)
        last = time.monotonic()
        tick_s = 0.002  # pacing granularity: 11 bytes at 5760 B/s
        while not self._stop.is_set():
            r, _, _ = select.select([d.src_fd for d in dirs], [], [], tick_s)
            now = time.monotonic()
            dt = now - last
            last = now
            for d in dirs:
                if d.src_fd in r:
                    self._read(d)
                self._drain(d, dt)

    def _read(self, d: Direction) -> None:
        while True:
            try:
                data = os.read(d.src_fd, 4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # the other end has no reader yet (EIO): nothing to relay
                return
            if not data:
                return
            d.bytes_in += len(data)
            room = self.buffer_bytes - len(d.buffer)
            if room >= len(data):
                d.buffer += data
                d._dropping = False
            else:
                d.buffer += data[: max(0, room)]
                d.bytes_dropped += len(data) - max(0, room)
                if not d._dropping:
                    d.drop_runs += 1
                    d._dropping = True
            d.peak_buffer_bytes = max(d.peak_buffer_bytes, len(d.buffer))

    def _drain(self, d: Direction, dt_s: float) -> None:
        # The credit is capped at a few milliseconds of line time: an idle radio
        # does not save up bandwidth for a later burst.
        d._credit = min(d._credit + dt_s * self.byte_rate_Bps, 0.05 * self.byte_rate_Bps + 1)
        n = min(int(d._credit), len(d.buffer))
        if n <= 0:
            return
        try:
            sent = os.write(d.dst_fd, d.buffer[:n])
        except (BlockingIOError, InterruptedError):
            return  # the receiving terminal is full: hold (the buffer overflows next)
        except OSError:
            sent = n  # nobody can receive: the bytes are gone, as over the air
        del d.buffer[:sent]
        d._credit -= sent
        d.bytes_out += sent

    def report(self) -> dict[str, float]:
        out: dict[str, float] = {"byte_rate_Bps": self.byte_rate_Bps}
        for name, d in (("a_to_b", self.a_to_b), ("b_to_a", self.b_to_a)):
            for k in ("bytes_in", "bytes_out", "bytes_dropped", "drop_runs", "peak_buffer_bytes"):
                out[f"{name}_{k}"] = getattr(d, k)
        return out

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for path in self._links:
            with contextlib.suppress(OSError):
                os.unlink(path)
        for fd in self._fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._fds = []

    def __enter__(self) -> RadioLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m sim_vehicles.radiolink",
        description="Two pseudo-terminals joined at a serial radio's byte rate.",
    )
    p.add_argument("--baud", type=int, default=57600, help="line rate, 8N1 (default 57600)")
    p.add_argument("--buffer-bytes", type=int, default=2048,
                   help="transmit buffer per direction; overflow is dropped (default 2048)")
    p.add_argument("--scale", type=float, default=1.0,
                   help="multiply the byte rate, e.g. by the fleet's --speedup (default 1)")
    p.add_argument("--link-a", default=None, metavar="PATH", help="symlink to device A")
    p.add_argument("--link-b", default=None, metavar="PATH", help="symlink to device B")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s")
    args = p.parse_args(argv)
    try:
        radio = RadioLink(args.baud, args.buffer_bytes, args.scale)
    except (ValueError, OSError) as exc:
        print(f"radiolink: error: {exc}", file=sys.stderr)
        return 2
    radio.symlink(args.link_a, args.link_b)
    print(f"A {args.link_a or radio.device_a}", flush=True)
    print(f"B {args.link_b or radio.device_b}", flush=True)
    radio.start()
    t0 = time.monotonic()
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        radio.stop()
    r = radio.report()
    print(" ".join(f"{k}={v:g}" for k, v in r.items()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

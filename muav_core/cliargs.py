"""Argument types and up-front checks shared by every ``muav`` command.

Every command checks its numbers, files, link URLs, ports and output paths
while its arguments are parsed, before it does any work, and reports a bad one
as a single line ``muav COMMAND: error: argument --NAME: WHAT`` with exit
status 2 (:class:`Parser`). Checks that need more than one argument or the
scenario (a duration shorter than one step, N listening ports) raise
:class:`ArgError`, which :func:`muav.cli.main` prints the same way.

Output paths follow one rule: an output directory (``--out DIR``,
``--workdir``) and the missing parent folders of an output file (``--tlog``)
are created when the command starts writing; a path that cannot be created
(a parent is a file, no permission), an existing file given as a directory or
an existing directory given as a file is refused up front.

Only the standard library is imported here: every ``muav`` invocation loads it.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn


class ArgError(ValueError):
    """A bad command-line argument found after parsing; the message names it."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``PROG: error: MESSAGE``.

    argparse prints the usage and then the message; a user who typed one bad
    value wants only the message (``--help`` still shows the usage).
    Subparsers made by :meth:`add_subparsers` are of this class too.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, rates, speed-ups, timeouts)."""
    x = _number(text)
    if not (x > 0 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return x


def positive_or_inf(text: str) -> float:
    """A number > 0; ``inf`` allowed (no limit), ``nan`` not."""
    x = _number(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number or inf, got {text!r}")
    return x


def finite_float(text: str) -> float:
    """Any finite number."""
    x = _number(text)
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return x


def float_in(lo: float, hi: float) -> Callable[[str], float]:
    """A number in the half-open interval (lo, hi]."""

    def check(text: str) -> float:
        x = _number(text)
        if not lo < x <= hi:
            raise argparse.ArgumentTypeError(f"must be in ({lo:g}, {hi:g}], got {text!r}")
        return x

    return check


def int_in(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An integer in [lo, hi] (no upper bound when ``hi`` is None)."""

    def check(text: str) -> int:
        n = _integer(text)
        if n < lo or (hi is not None and n > hi):
            span = f"at least {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {text!r}")
        return n

    return check


non_negative_int = int_in(0)
"""Seeds."""
positive_int = int_in(1)
"""Counts: runs, repeats, workers, instances."""
port = int_in(1, 65535)
"""A TCP or UDP port number."""


def sysid_list(text: str) -> str:
    """``SYSID[,SYSID...]``: MAVLink system ids 1..255 (kept as given)."""
    for part in text.split(","):
        try:
            n = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected SYSID[,SYSID...] of integers, got {text!r}"
            ) from None
        if not 1 <= n <= 255:
            raise argparse.ArgumentTypeError(f"system id {n} not in [1, 255]")
    return text


def fault_value(probability: bool) -> Callable[[str], str]:
    """A fault flag's ``VALUE`` or ``UP:DOWN``: probabilities in [0, 1], else ms >= 0."""
    from muav_core.mavlink.faults import parse_pair

    def check(text: str) -> str:
        try:
            pair = parse_pair(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected VALUE or UP:DOWN, got {text!r}") from None
        for x in pair:
            if probability and not 0.0 <= x <= 1.0:
                raise argparse.ArgumentTypeError(f"{x:g} is not a probability in [0, 1]")
            if not probability and not (x >= 0.0 and math.isfinite(x)):
                raise argparse.ArgumentTypeError(f"{x:g} is not a finite delay >= 0 ms")
        return text

    return check


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def input_file(text: str) -> Path:
    """An existing, readable regular file."""
    path = Path(text).expanduser()
    try:
        with open(path, "rb"):
            pass
    except IsADirectoryError:
        raise argparse.ArgumentTypeError(f"{text}: is a directory, not a file") from None
    except FileNotFoundError:
        raise argparse.ArgumentTypeError(f"{text}: no such file") from None
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text}: cannot read: {_why(exc)}") from None
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: not a regular file")
    return path


def text_file(text: str) -> Path:
    """An :func:`input_file` that is UTF-8 text."""
    path = input_file(text)
    try:
        path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise argparse.ArgumentTypeError(
            f"{text}: not UTF-8 text (byte {exc.start})"
        ) from None
    return path


@dataclass(frozen=True)
class TlogLayout:
    """How a file splits into tlog records (``muav_core/mavlink/links.py``, ``TlogWriter``).

    Attributes
    ----------
    records : int
        Whole records from the start of the file (all of them, or up to ``limit``).
    end : int
        Byte offset just after the last whole record read.
    size : int
        The file's size in bytes.
    cut : bool
        The bytes after ``end`` begin a record that the file cuts off (a run that
        crashed mid-write), rather than bytes that start no record at all.
    """

    records: int
    end: int
    size: int
    cut: bool

    def problem(self) -> str | None:
        """Why the file is not a tlog at all (no whole record at its start), else None."""
        if self.records:
            return None
        if self.size == 0:
            return "empty file"
        if self.cut:
            return f"its first record is cut off ({self.size} bytes)"
        return "it does not start with a timestamped MAVLink record"


_MAVLINK_V1, _MAVLINK_V2 = 0xFE, 0xFD
_STAMP_BYTES = 8


def tlog_layout(path: str | Path, limit: int | None = None) -> TlogLayout:
    """Walk the records of a tlog by their headers (no decoding, no CRC); ``limit``: stop early.

    Each record is an 8-byte timestamp and one MAVLink frame, whose length its
    header gives: MAVLink 1 (magic 0xFE) or 2 (0xFD, 13 more bytes when signed).
    """
    size = os.path.getsize(path)
    records = end = 0
    with open(path, "rb") as f:
        while limit is None or records < limit:
            head = f.read(_STAMP_BYTES + 3)
            if not head:
                return TlogLayout(records, end, size, cut=False)
            if len(head) < _STAMP_BYTES + 1:
                return TlogLayout(records, end, size, cut=True)
            magic = head[_STAMP_BYTES]
            if magic not in (_MAVLINK_V1, _MAVLINK_V2):
                return TlogLayout(records, end, size, cut=False)
            if len(head) < _STAMP_BYTES + 3:
                return TlogLayout(records, end, size, cut=True)
            n = head[_STAMP_BYTES + 1]
            if magic == _MAVLINK_V2:
                frame = 10 + n + 2 + (13 if head[_STAMP_BYTES + 2] & 1 else 0)
            else:
                frame = 6 + n + 2
            if end + _STAMP_BYTES + frame > size:
                return TlogLayout(records, end, size, cut=True)
            end += _STAMP_BYTES + frame
            records += 1
            f.seek(end)
    return TlogLayout(records, end, size, cut=False)


def tlog_file(text: str) -> Path:
    """An :func:`input_file` that starts with a whole tlog record (a cut-off end is allowed)."""
    path = input_file(text)
    why = tlog_layout(path, limit=1).problem()
    if why is not None:
        raise argparse.ArgumentTypeError(f"{text}: not a tlog ({why})")
    return path


def scenario_spec(text: str) -> str:
    """``paper``, ``mc:SEED:RUN`` (checked when loaded) or a readable UTF-8 TOML file."""
    from muav_core.sources import is_named_scenario

    if is_named_scenario(text):
        return text
    text_file(text)
    return text


def signing_key_file(text: str) -> str:
    """A MAVLink 2 signing key file that :func:`muav_core.mavlink.signing.load_key` accepts."""
    from muav_core.mavlink.signing import SigningKeyError, load_key

    input_file(text)
    try:
        load_key(text)
    except SigningKeyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _creatable(path: Path, text: str) -> None:
    """Whether the missing folders up to ``path`` can be made (nearest existing one)."""
    parent = path.parent
    while not parent.exists():
        if parent.is_symlink():  # a dangling link: mkdir would fail
            raise argparse.ArgumentTypeError(f"{text}: {parent} is a broken symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: cannot create it, {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: cannot create it in {parent}: permission denied")


def output_dir(text: str) -> Path:
    """A directory to write into: existing, or creatable (it is created when written)."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    path = Path(text).expanduser()
    if path.exists():
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{text}: directory not writable")
        return path
    _creatable(path, text)
    return path


def output_file(text: str) -> Path:
    """A file to write: not a directory; its missing parent folders are created when written."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    path = Path(text).expanduser()
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a directory, not a file")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise argparse.ArgumentTypeError(f"{text}: file not writable")
        return path
    _creatable(path, text)
    return path


def make_parent(path: Path, arg: str) -> Path:
    """Create an output file's missing parent folders (the rule above); returns ``path``."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArgError(
            f"argument {arg}: {path}: cannot create {path.parent}: {_why(exc)}"
        ) from None
    return path


def make_dir(path: Path, arg: str) -> Path:
    """Create an output directory and its missing parents; returns ``path``."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArgError(f"argument {arg}: {path}: cannot create it: {_why(exc)}") from None
    return path


def _probe_listen(url: str, scheme: str, host: str, port_no: int) -> None:
    """Bind and release the listening address as the link will: in use, not local, bad host."""
    kind = socket.SOCK_DGRAM if scheme == "udpin" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:  # as TcpServerLink: a port in TIME_WAIT is free
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port_no))
        except socket.gaierror as exc:
            raise argparse.ArgumentTypeError(
                f"{url}: unknown host {host!r} ({exc.strerror})"
            ) from None
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise argparse.ArgumentTypeError(
                    f"{url}: port {port_no} is already in use (another ground station?)"
                ) from None
            raise argparse.ArgumentTypeError(f"{url}: cannot listen: {_why(exc)}") from None


def check_link_url(url: str, probe: bool = True) -> str:
    """A link URL, parsed by the link factory's own parser; listening addresses probed.

    A ``udpin``/``tcpin`` address is bound and released at once (in use, or not
    an address of this machine, fails here); a ``udpout`` host must resolve; a
    ``udpout``/``tcp`` port must not be 0. A ``tcp`` host is not resolved: the
    link waits for a name that does not resolve yet, by design.

    Raises
    ------
    argparse.ArgumentTypeError
        The URL and what is wrong with it.
    """
    from muav_core.mavlink.framing import LinkError
    from muav_core.mavlink.links import parse_url

    try:
        scheme, where, number = parse_url(url)
    except LinkError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if scheme in ("udpout", "tcp") and number == 0:
        raise argparse.ArgumentTypeError(f"{url}: port 0 is only for a listening URL")
    if scheme == "udpout":
        try:
            socket.getaddrinfo(where, number, socket.AF_INET, socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise argparse.ArgumentTypeError(
                f"{url}: unknown host {where!r} ({exc.strerror})"
            ) from None
    if probe and scheme in ("udpin", "tcpin"):
        _probe_listen(url, scheme, where, number)
    if scheme == "tlog":
        input_file(where)
    return url


def link_url(text: str) -> str:
    """An argparse type: :func:`check_link_url` with the listening address probed."""
    return check_link_url(text)


def check_listen_ports(url: str, sysids: Sequence[int], arg: str) -> None:
    """``udpin:HOST:PORT`` opened by aircraft ``s`` on PORT + s - 1: every port free.

    Raises
    ------
    ArgError
        The argument, the URL and the first aircraft whose port is in use.
    """
    from muav_core.mavlink.links import parse_url

    scheme, host, first = parse_url(url)
    if scheme != "udpin" or first == 0:
        return
    for s in sysids:
        p = first + s - 1
        if p > 65535:
            raise ArgError(f"argument {arg}: {url}: aircraft {s} would listen on port {p}")
        try:
            _probe_listen(url, scheme, host, p)
        except argparse.ArgumentTypeError as exc:
            raise ArgError(f"argument {arg}: aircraft {s} listens on port {p}: {exc}") from None


def check_duration(duration_s: float | None, dt_s: float, arg: str = "--duration") -> None:
    """A run of ``duration_s`` has at least one step of ``dt_s``."""
    if duration_s is not None and duration_s < dt_s:
        raise ArgError(
            f"argument {arg}: {duration_s:g} s is shorter than one step of the scenario "
            f"(dt_s = {dt_s:g} s)"
        )


def default_help(text: str) -> str:
    """``text (default: %(default)s)``, the form every option's help takes."""
    return f"{text} (default: %(default)s)"


__all__ = [
    "ArgError",
    "Parser",
    "TlogLayout",
    "check_duration",
    "check_link_url",
    "check_listen_ports",
    "default_help",
    "fault_value",
    "finite_float",
    "float_in",
    "input_file",
    "int_in",
    "link_url",
    "make_dir",
    "make_parent",
    "non_negative_int",
    "output_dir",
    "output_file",
    "port",
    "positive_float",
    "positive_int",
    "positive_or_inf",
    "scenario_spec",
    "signing_key_file",
    "sysid_list",
    "text_file",
    "tlog_file",
    "tlog_layout",
]

"""The muav MAVLink dialect: generated with pymavlink's mavgen, cached, registered.

This is the only module of the project that imports pymavlink's generator or a
generated dialect module; everything else gets the module from :func:`load`.

On first use the dialect XML shipped beside this file (``muav.xml``, which
includes ``ardupilotmega.xml``) is compiled with mavgen into a per-user cache
directory, ``$XDG_CACHE_HOME/muav/dialect-<key>/`` (``~/.cache`` when unset),
never into site-packages. ``<key>`` hashes the XML, pymavlink's version and the
included XMLs, so a changed file or a new pymavlink regenerates. Includes resolve
relative to the XML file, so pymavlink's shipped XMLs are copied beside it.
Generation writes into a temporary directory and renames it into place, so
concurrent processes (parallel tests) never see a half-written module.

The module is registered as ``pymavlink.dialects.v20.muav`` and, because
``mavutil.set_dialect`` looks in ``v10`` until it has seen a MAVLink 2 frame, the
same MAVLink 2 module is also registered as ``pymavlink.dialects.v10.muav``. After
:func:`load`, ``mavutil.mavlink_connection(url, dialect="muav")`` works in-process.

Other programs (MAVProxy, mavlogdump) import dialects by name from pymavlink's
package, so run them through this module, which registers the dialect first::

    python -m muav_core.mavlink.dialect run mavproxy.py --dialect=muav --master=...
    python -m muav_core.mavlink.dialect run mavlogdump.py --dialect=muav run.tlog
    python -m muav_core.mavlink.dialect path        # where the generated module is
    python -m muav_core.mavlink.dialect standalone  # XML for MAVSDK load_custom_xml

MAVSDK's ``MavlinkDirect.load_custom_xml`` takes XML text without includes (its
parser has the common set built in): pass :func:`standalone_xml`.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.machinery
import importlib.util
import io
import os
import re
import runpy
import shutil
import sys
import tempfile
from functools import cache
from pathlib import Path
from types import ModuleType

DIALECT_NAME = "muav"
MODULE_NAME_V20 = "pymavlink.dialects.v20.muav"
MODULE_NAME_V10 = "pymavlink.dialects.v10.muav"

MSG_ID_RADAR = 61000
MSG_ID_STEP = 61001


def xml_path() -> Path:
    """The dialect XML shipped inside the package."""
    return Path(__file__).with_name("muav.xml")


def _pymavlink_xml_dir() -> Path:
    import pymavlink.dialects.v20 as v20

    return Path(v20.__file__).parent


def _pymavlink_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pymavlink")
    except PackageNotFoundError:  # pragma: no cover - vendored pymavlink
        return "unknown"


def _cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "muav"


def cache_key() -> str:
    """Hash of our XML, pymavlink's version and pymavlink's XMLs (16 hex digits)."""
    h = hashlib.sha256()
    h.update(xml_path().read_bytes())
    h.update(_pymavlink_version().encode())
    for p in sorted(_pymavlink_xml_dir().glob("*.xml")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Directory holding the XMLs and the generated ``muav.py`` for this key."""
    return _cache_root() / f"dialect-{cache_key()}"


def _generate(target: Path) -> None:
    from pymavlink.generator import mavgen

    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".gen-", dir=target.parent))
    try:
        for p in _pymavlink_xml_dir().glob("*.xml"):
            shutil.copyfile(p, tmp / p.name)
        shutil.copyfile(xml_path(), tmp / "muav.xml")
        opts = mavgen.Opts(
            str(tmp / "muav.py"), wire_protocol="2.0", language="Python3", validate=True
        )
        out = io.StringIO()
        with contextlib.redirect_stdout(out):  # mavgen narrates every file it parses
            ok = mavgen.mavgen(opts, [str(tmp / "muav.xml")])
        if not ok:
            raise RuntimeError(f"mavgen failed on {xml_path()}:\n{out.getvalue()}")
        try:
            os.rename(tmp, target)
        except OSError:
            # Another process won the race; its result is identical.
            if not (target / "muav.py").exists():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def module_path() -> Path:
    """Path of the generated module, generating it if needed."""
    target = cache_dir()
    if not (target / "muav.py").exists():
        _generate(target)
    return target / "muav.py"


def _bytecode_spec(path: Path) -> importlib.machinery.ModuleSpec | None:
    """Spec loading the generated module from bytecode kept beside it in our cache.

    The module is ~1 MB of Python: compiling it costs ~0.35 s per process, and
    Python's own bytecode cache is off where ``PYTHONDONTWRITEBYTECODE`` is set (as
    on this project's machines). The cache directory is keyed by the source's
    content, so bytecode compiled once stays valid; it is named by interpreter.
    """
    import importlib.machinery
    import py_compile

    pyc = path.with_name(f"muav.{sys.implementation.cache_tag}.pyc")
    try:
        if not pyc.exists():
            py_compile.compile(str(path), cfile=str(pyc), doraise=True)  # atomic write
        loader = importlib.machinery.SourcelessFileLoader(MODULE_NAME_V20, str(pyc))
        return importlib.util.spec_from_file_location(MODULE_NAME_V20, str(path), loader=loader)
    except (OSError, py_compile.PyCompileError):
        return None


@cache
def load() -> ModuleType:
    """Generate (once), import and register the dialect; return the module.

    Idempotent and cheap after the first call in a process.
    """
    import pymavlink.dialects.v10 as v10
    import pymavlink.dialects.v20 as v20

    path = module_path()
    spec = _bytecode_spec(path) or importlib.util.spec_from_file_location(MODULE_NAME_V20, path)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise ImportError(f"cannot load generated dialect {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[MODULE_NAME_V20] = module
    spec.loader.exec_module(module)
    sys.modules[MODULE_NAME_V10] = module
    v20.muav = module
    v10.muav = module
    return module


def standalone_xml() -> str:
    """Our messages and enums without the ``<include>``, for MAVSDK ``load_custom_xml``."""
    text = xml_path().read_text()
    return re.sub(r"\s*<include>[^<]*</include>", "", text)


def _main(argv: list[str]) -> int:
    usage = "usage: python -m muav_core.mavlink.dialect path | standalone | run SCRIPT [ARGS...]"
    if not argv:
        print(usage, file=sys.stderr)
        return 2
    if argv[0] == "path":
        print(module_path())
        return 0
    if argv[0] == "standalone":
        sys.stdout.write(standalone_xml())
        return 0
    if argv[0] == "run" and len(argv) >= 2:
        load()
        os.environ.setdefault("MAVLINK20", "1")
        # Console scripts live beside the interpreter even when its bin/ is not on PATH.
        beside = Path(sys.executable).parent / argv[1]
        script = shutil.which(argv[1]) or (str(beside) if beside.exists() else argv[1])
        sys.argv = [script, *argv[2:]]
        runpy.run_path(script, run_name="__main__")
        return 0
    print(usage, file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main(sys.argv[1:]))

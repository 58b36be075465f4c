"""The shell command blocks of the README and ``docs/``, with how the tests run each.

A fenced block whose language is ``sh`` is a command block. The HTML comment on the line
just before its fence, if any, says how the tests treat it:

``<!-- test: skip REASON -->``
    not run here, for the stated reason (hardware, root, a long sweep).
``<!-- test: sub 'OLD' 'NEW' ['OLD2' 'NEW2' ...] -->``
    run with each ``OLD`` replaced by ``NEW`` (a shorter ``--duration``, a smaller sweep).
``<!-- sitl-... -->``
    run by ``tests/integration/test_sitl.py`` against the real ArduPlane SITL binary.

Every other ``sh`` block is run as written. Blocks of one document run in order in one
working directory, so a block may use what an earlier one left (``out/demo``).
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DOCUMENTS = (REPO / "README.md", *sorted((REPO / "docs").glob("*.md")))

_FENCE = re.compile(r"^```(\S*)\s*$")
_MARK = re.compile(r"^<!--\s*(.*?)\s*-->\s*$")


@dataclass(frozen=True)
class Block:
    """One fenced block of a document."""

    path: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    mark: str  # the comment before the fence, without ``<!--``/``-->``; "" if none

    @property
    def name(self) -> str:
        return f"{self.path.relative_to(REPO)}:{self.line}"

    @property
    def skip_reason(self) -> str | None:
        if self.mark.startswith("test: skip"):
            return self.mark[len("test: skip") :].strip()
        return None

    @property
    def runs_elsewhere(self) -> bool:
        return self.mark.startswith("sitl-")

    def command(self) -> str:
        """The block's text as the test runs it (with any ``sub`` replacements made)."""
        text = self.text
        if self.mark.startswith("test: sub"):
            words = shlex.split(self.mark[len("test: sub") :])
            if not words or len(words) % 2:
                raise ValueError(f"{self.name}: 'test: sub' takes OLD NEW pairs")
            for old, new in zip(words[::2], words[1::2], strict=True):
                if old not in text:
                    raise ValueError(f"{self.name}: {old!r} is not in the block")
                text = text.replace(old, new)
        return text


def blocks(path: Path) -> list[Block]:
    """Every fenced block of ``path`` in order."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out: list[Block] = []
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        k = start - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        mark = _MARK.match(lines[k]) if k >= 0 else None
        out.append(
            Block(path, start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n",
                  mark.group(1) if mark else "")
        )
        i = j + 1
    return out


def command_blocks() -> list[Block]:
    """The ``sh`` blocks of every document."""
    return [b for p in DOCUMENTS for b in blocks(p) if b.lang == "sh"]

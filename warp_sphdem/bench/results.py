"""The results file ``bench/results/<card>.json``: its name, the commit and date every row carries, the
file rewritten after every row, and the merge of several files of one card."""

from __future__ import annotations

import datetime as _dt
import json
import os
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def card_name(device) -> str:
    """``cpu`` or the GPU's name with spaces as ``_`` (the results file's stem)."""
    return "cpu" if not device.is_cuda else device.name.replace(" ", "_")


def git_commit() -> str:
    """The commit of the source tree: ``WARP_SPHDEM_COMMIT`` if set, else ``git rev-parse`` of the tree
    this package was imported from (``+dirty`` when tracked files differ), else ``unknown``."""
    env = os.environ.get("WARP_SPHDEM_COMMIT", "").strip()
    if env:
        return env
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def json_default(o):
    """numpy scalars and arrays as JSON numbers and lists; anything else as its string."""
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


class ResultsFile:
    """The rows of one run on one card in ``<out>/<card>.json``, beside the rows of earlier runs on the same
    card whose names this run does not measure (``fresh``: those are dropped)."""

    def __init__(self, out: Path, device, head: dict, fresh: bool):
        self.path = Path(out) / f"{card_name(device)}.json"
        self.head = head
        self.rows: list[dict] = []
        self.kept: list[dict] = []
        if not fresh and self.path.exists():
            try:
                old = json.loads(self.path.read_text())
                if old.get("device_name") == device.name:
                    self.kept = list(old.get("results", []))
            except (OSError, ValueError):
                self.kept = []

    def add(self, row: dict):
        self.rows.append(row)
        self.save()

    def save(self):
        """Rewrites the file (after every row: a run cut short keeps what it measured)."""
        names = {r["name"] for r in self.rows}
        doc = dict(self.head, results=[r for r in self.kept if r.get("name") not in names] + self.rows)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, indent=1, default=json_default) + "\n")
        tmp.replace(self.path)


def merge_results(paths, out) -> dict:
    """One results file from several of the same card: rows by name, a later file's row replacing an
    earlier one's; the header (copy bandwidth, date) of the last file, its ``command`` every file's
    command in order (each once), joined by "; "."""
    docs = [json.loads(Path(p).read_text()) for p in paths]
    names = {d.get("device_name") for d in docs}
    if len(names) != 1:
        raise ValueError(f"files of different cards: {sorted(map(str, names))}")
    rows: dict = {}
    for d in docs:
        for r in d.get("results", []):
            rows.pop(r["name"], None)
            rows[r["name"]] = r
    doc = {k: v for k, v in docs[-1].items() if k != "results"}
    commands = [c for d in docs for c in str(d.get("command", "")).split("; ") if c]
    if commands:
        doc["command"] = "; ".join(dict.fromkeys(commands))
    doc["results"] = list(rows.values())
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(doc, indent=1) + "\n")
    return doc

"""Step records of ``gingercal pipeline``: a step is skipped when the hashes of its inputs and its settings are unchanged.

Each step owns a folder under the output folder.  While it runs, the folder holds
``.key`` (the key of the inputs it is working from); when it has finished, the
step writes ``step.json`` (format ``gingercal.pipeline-step``) atomically, last.
So a step killed half-way has a ``.key`` and no ``step.json``: rerun with the same
inputs, it resumes in the same folder (the batch steps skip every finished
simulation); rerun with other inputs, the folder is cleared first.

The key is the SHA-256 of the step's name, the gingercal version, its settings and
the content hashes of its input files (not their paths, nor their times): an
upstream step that reruns and writes the same bytes does not make its
downstream steps rerun.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from gingercal._version import __version__
from gingercal.io.atomic import atomic_write_text, write_json
from gingercal.io.provenance import sha256_file, utc_now

STEP_FORMAT = "gingercal.pipeline-step"
STEP_FORMAT_VERSION = 1
RECORD = "step.json"
KEY_FILE = ".key"

InputFiles = Mapping[str, "Path | Sequence[Path]"]


def _hashes(inputs: InputFiles) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, p in sorted(inputs.items()):
        out[name] = [sha256_file(x) for x in p] if isinstance(p, (list, tuple)) else sha256_file(p)
    return out


def _jsonable(x: Any) -> Any:
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def step_key(step: str, settings: Mapping[str, Any], inputs: InputFiles) -> tuple[str, dict[str, Any]]:
    """``(key, what it was made from)`` of a step with these settings and input files."""
    basis = {"step": step, "gingercal_version": __version__, "settings": _jsonable(settings),
             "inputs": _hashes(inputs)}
    text = json.dumps(basis, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest(), basis


@dataclass
class StepRecord:
    """A finished step: its key, outputs (name -> path under the output folder) and result summary."""

    step: str
    key: str
    outputs: dict[str, str]
    result: dict[str, Any]
    seconds: float
    finished: str
    basis: dict[str, Any] = field(default_factory=dict)
    output_sha256: dict[str, str] = field(default_factory=dict)

    def path(self, out: Path, name: str) -> Path:
        return out / self.outputs[name]

    def to_json(self) -> dict[str, Any]:
        return {"format": STEP_FORMAT, "format_version": STEP_FORMAT_VERSION, "gingercal_version": __version__,
                "step": self.step, "key": self.key, "made_from": self.basis, "outputs": self.outputs,
                "output_sha256": self.output_sha256, "result": self.result, "seconds": self.seconds,
                "finished": self.finished}


def load_record(out: Path, folder: str, step: str, key: str) -> StepRecord | None:
    """The finished record of ``step`` in ``out/folder`` if it was made with ``key`` and its outputs are intact."""
    p = out / folder / RECORD
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if doc.get("format") != STEP_FORMAT or doc.get("step") != step or doc.get("key") != key:
        return None
    outputs = doc.get("outputs") or {}
    sums = doc.get("output_sha256") or {}
    for name, rel in outputs.items():
        f = out / rel
        if not f.is_file() or sums.get(name) != sha256_file(f):
            return None  # an output was removed or edited: the step runs again
    return StepRecord(step, key, dict(outputs), doc.get("result") or {}, float(doc.get("seconds", 0.0)),
                      doc.get("finished", ""), doc.get("made_from") or {}, dict(sums))


def begin(out: Path, folder: str, key: str) -> Path:
    """Prepare ``out/folder`` for a run with ``key``: keep a half-finished run of the same key, else clear it."""
    d = out / folder
    kf = d / KEY_FILE
    if d.exists():
        old = kf.read_text(encoding="utf-8").strip() if kf.is_file() else None
        if old != key:
            shutil.rmtree(d)
    d.mkdir(parents=True, exist_ok=True)
    if not kf.is_file():
        atomic_write_text(kf, key + "\n")
    (d / RECORD).unlink(missing_ok=True)
    return d


def finish(out: Path, folder: str, step: str, key: str, basis: dict, outputs: Mapping[str, Path],
           result: dict[str, Any], seconds: float) -> StepRecord:
    """Write ``step.json`` (last, atomically) and return the record."""
    rel = {name: str(Path(p).resolve().relative_to(out.resolve())) for name, p in outputs.items()}
    sums = {name: sha256_file(p) for name, p in outputs.items()}
    rec = StepRecord(step, key, rel, _jsonable(result), round(seconds, 3), utc_now(), basis, sums)
    write_json(out / folder / RECORD, rec.to_json())
    return rec

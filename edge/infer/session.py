"""ONNX Runtime sessions for the shipped models, set up for a small shared CPU.

A model is a ``.onnx`` file with its card ``.json`` beside it (``models/export.py`` writes
both). ``load_model`` checks the file against the card's sha256 before ORT sees it, so a
truncated copy or a model swapped under a card is refused with the file's name and the
expected hash. Sessions run sequentially on ``threads`` intra-op threads that sleep when
idle (spinning off: the Numba SGM needs the same cores right after), and allocate from a
CPU arena that grows by exactly what is requested (``kSameAsRequested``), so with fixed
tile shapes the memory is flat after the first run.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import onnxruntime as ort

from edge.core.errors import ModelError

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
_ARENA_REGISTERED = False


@dataclass(frozen=True, slots=True)
class SessionConfig:
    """threads: intra-op threads (>= 1); spinning: let idle ORT threads spin; arena: the
    shared CPU arena (off: plain malloc/free per run); mem_pattern: ORT's per-shape memory
    plan (one block per run sized from the first run of a shape). Off by default: at
    640x480 it held 116 MB more for the feature net than the arena alone, at no measured
    speed (BENCHMARKS.md "Issue 16: lean on-board path", bench/memory.py --components)."""

    threads: int = 2
    spinning: bool = False
    arena: bool = True
    mem_pattern: bool = False

    def __post_init__(self) -> None:
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")


@dataclass(frozen=True, slots=True)
class ModelFile:
    """A verified model: path, its bytes' sha256 and its card."""

    path: Path
    sha256: str
    card: dict[str, Any]


def resolve_model(name_or_path: str | Path) -> Path:
    """``msnet3`` -> models/msnet3.onnx; a path is taken as it is."""
    p = Path(name_or_path)
    if p.suffix != ".onnx" and not p.exists() and "/" not in str(name_or_path):
        return MODELS_DIR / f"{name_or_path}.onnx"
    return p


def load_model(path: str | Path, expected_sha256: str | None = None) -> ModelFile:
    """Read the model's card and check the file's sha256 against it (or ``expected_sha256``).

    Raises ModelError naming the file (and the expected sha256 where one is known)."""
    path = resolve_model(path)
    card_path = path.with_suffix(".json")
    card: dict[str, Any] = {}
    if card_path.is_file():
        try:
            card = json.loads(card_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ModelError(str(card_path), f"model card unreadable: {exc}") from exc
    want = expected_sha256 or card.get("sha256")
    if not path.is_file():
        raise ModelError(str(path), "model file not found", want)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(str(path), f"cannot read: {exc.strerror}", want) from exc
    got = hashlib.sha256(data).hexdigest()
    if want is None:
        raise ModelError(str(path), f"no model card {card_path.name} and no expected sha256")
    if got != want:
        raise ModelError(str(path), f"corrupt or wrong model: sha256 is {got}", want)
    return ModelFile(path, got, card)


def _register_arena() -> None:
    global _ARENA_REGISTERED
    if _ARENA_REGISTERED:
        return
    cfg = ort.OrtArenaCfg(
        {
            "arena_extend_strategy": 1,  # kSameAsRequested
            "max_mem": 0,
            "initial_chunk_size_bytes": -1,
            "max_dead_bytes_per_chunk": -1,
            "initial_growth_chunk_size_bytes": -1,
        }
    )
    info = ort.OrtMemoryInfo(
        "Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT
    )
    ort.create_and_register_allocator(info, cfg)
    _ARENA_REGISTERED = True


def make_session(model: ModelFile, config: SessionConfig | None = None) -> ort.InferenceSession:
    """An InferenceSession on the CPU for a verified model."""
    config = config or SessionConfig()
    _register_arena()
    so = ort.SessionOptions()
    so.intra_op_num_threads = config.threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    so.enable_cpu_mem_arena = config.arena
    so.enable_mem_pattern = config.mem_pattern
    if config.arena:
        so.add_session_config_entry("session.use_env_allocators", "1")
    spin = "1" if config.spinning else "0"
    so.add_session_config_entry("session.intra_op.allow_spinning", spin)
    so.add_session_config_entry("session.inter_op.allow_spinning", spin)
    try:
        return ort.InferenceSession(str(model.path), so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # ORT raises its own exception types (Fail, InvalidGraph, ...)
        raise ModelError(str(model.path), f"onnxruntime cannot load it: {exc}") from exc

"""``gingercal pipeline``: the lab's whole chain from one lab file, each step cached by its inputs' hashes."""

from gingercal.pipeline.manifest import FORMAT, FORMAT_VERSION, BenchStep, Manifest, read_manifest
from gingercal.pipeline.run import PipelineError, PipelineResult, StepStatus, run_pipeline
from gingercal.pipeline.steps import STEP_NAMES

__all__ = ["FORMAT", "FORMAT_VERSION", "STEP_NAMES", "BenchStep", "Manifest", "PipelineError", "PipelineResult",
           "StepStatus", "read_manifest", "run_pipeline"]

"""``python -m estimation bench-long``: one trial's time and memory as its recording grows.

Per duration it generates one held-out trial of that length (:class:`synth.CohortSpec`'s
``duration_s``), estimates it in a fresh process pinned to one core with one BLAS thread, and
prints the process's CPU time and peak memory beside the estimate's displacement and force
NRMSE against the simulator's truth (uncalibrated: a single trial has no other patients' plates).
The child is a separate process so that each peak is that duration's own.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from synth import CohortSpec, generate_cohort

from .bench import one_blas_thread, pin_to_one_core
from .truth import Truth, _against_truth

SEED = 4242


def measure(bundle: Path, result_path: Path) -> dict[str, float]:
    """Estimate ``bundle`` in this process; its result goes to ``result_path``, its cost is returned."""
    from ..pipeline import run_trial  # noqa: PLC0415 - imported here so that the import is not timed

    start = time.process_time()
    result = run_trial(bundle)
    cpu = time.process_time() - start
    result_path.write_text(json.dumps(result))
    return {"cpu_s": cpu, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main(*, durations: list[float], camera_hz: float) -> None:
    """Print each duration's cost and accuracy (one core, one BLAS thread, a fresh process each)."""
    print(f"one held-out trial at {camera_hz:g} Hz, one core; NRMSE against the truth, uncalibrated")
    print(f"{'duration s':>10} {'CPU s':>7} {'peak MB':>8} {'displacement':>13} {'force':>7}")
    for duration in durations:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            spec = CohortSpec(
                aclr_patients=1, control_patients=0, weeks=1, camera_hz=camera_hz, target_tests=1, duration_s=duration
            )
            generate_cohort(folder, seed=SEED, spec=spec, family="held_out")
            truth = Truth.read(folder)
            (path,) = truth.document["trials"]
            child = [sys.executable, "-m", "estimation.tools.bench_long", "--child", str(folder / path)]
            done = subprocess.run(
                [*child, str(folder / "out")],
                env=one_blas_thread(),
                preexec_fn=pin_to_one_core,
                capture_output=True,
                text=True,
                check=True,
            )
            cost = json.loads(done.stdout.strip().splitlines()[-1])
            result = json.loads((folder / "out").read_text())
            x, f = _against_truth(result, truth.series(path), (0.0, duration))
            print(f"{duration:>10g} {cost['cpu_s']:>7.1f} {cost['peak_mb']:>8.0f} {100 * x:>12.2f}% {100 * f:>6.2f}%")


if __name__ == "__main__" and sys.argv[1:2] == ["--child"]:
    print(json.dumps(measure(Path(sys.argv[2]), Path(sys.argv[3]))))

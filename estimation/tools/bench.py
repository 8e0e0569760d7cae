"""``python -m estimation bench``: the paper's Table I beside both methods on one seeded cohort.

Prints, per camera rate: the published figures, the ``paper`` and ``default`` methods on
the same synthetic cohort, the error ratio (default error / paper error, target <= 0.5),
and timings on one core: per trial, reading its bundle included (and the numeric part
alone), and the whole cohort run.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import build_result, estimate_kinematics, load_bundle, run_cohort
from ..io import read_cohort
from .synth import CohortSpec, generate_cohort

PUBLISHED = {
    "tests": 505,
    "displacement_accuracy_pct": 89.7,
    "force_accuracy_pct": 85.3,
    "reps_accuracy_pct": 97.4,
    "symmetry_accuracy_pct": 96.5,
}
TARGETS = {
    "displacement_accuracy_pct": 96.0,
    "force_accuracy_pct": 92.5,
    "reps_accuracy_pct": 99.7,
    "symmetry_accuracy_pct": 99.4,
}
METRICS = ("displacement_accuracy_pct", "force_accuracy_pct", "reps_accuracy_pct", "symmetry_accuracy_pct")


def _per_trial_ms(folder: Path, method: str, count: int = 40) -> tuple[float, float]:
    """Median time per trial over ``count`` trials: reading, estimate and result; and the same without reading."""
    _, bundles = read_cohort(folder)
    whole, numeric = [], []
    for bundle in bundles[:count]:
        start = time.perf_counter()
        data = load_bundle(bundle.path)
        loaded = time.perf_counter()
        build_result(data, estimate_kinematics(data, method=method))
        done = time.perf_counter()
        whole.append(done - start)
        numeric.append(done - loaded)
    return 1000.0 * float(np.median(whole)), 1000.0 * float(np.median(numeric))


def _fmt(value: float | None) -> str:
    return "   -  " if value is None else f"{value:6.1f}"


def bench_rate(camera_hz: float, *, seed: int, small: bool) -> dict[str, object]:
    spec = CohortSpec.small(camera_hz=camera_hz) if small else CohortSpec(camera_hz=camera_hz)
    with tempfile.TemporaryDirectory(prefix="aclpress-bench-") as tmp:
        folder = Path(tmp)
        start = time.perf_counter()
        generate_cohort(folder, seed=seed, spec=spec)
        generated = time.perf_counter() - start
        report: dict[str, object] = {"camera_hz": camera_hz, "generate_s": generated}
        for method in ("paper", "default"):
            start = time.perf_counter()
            result = run_cohort(folder, method=method)
            report[method] = result
            report[f"{method}_cohort_s"] = time.perf_counter() - start
            report[f"{method}_trial_ms"] = _per_trial_ms(folder, method)
    return report


def print_report(report: dict[str, object]) -> None:
    paper, default = report["paper"]["table1"], report["default"]["table1"]
    print(
        f"\n== camera {report['camera_hz']:g} Hz: {default['tests']} tests "
        f"(generated in {report['generate_s']:.1f} s) =="
    )
    print(f"{'metric':28s} {'published':>9s} {'paper':>7s} {'default':>7s} {'err ratio':>9s} {'target':>7s}")
    for key in METRICS:
        p, d = paper[key], default[key]
        ratio = (100 - d) / (100 - p) if p is not None and d is not None and p < 100 else None
        ratio_text = "   -  " if ratio is None else f"{ratio:9.2f}"
        print(f"{key:28s} {PUBLISHED[key]:9.1f} {_fmt(p):>7s} {_fmt(d):>7s} {ratio_text:>9s} {TARGETS[key]:7.1f}")
    for method in ("paper", "default"):
        whole, numeric = report[f"{method}_trial_ms"]
        print(
            f"{method:8s}: {whole:.1f} ms per trial on one core with file reading ({numeric:.1f} ms numeric), "
            f"cohort run {report[f'{method}_cohort_s']:.1f} s"
        )
    trends = report["default"]["trends"]
    for key in ("reps_normalized", "peak_force_normalized"):
        for side in ("estimated", "measured"):
            block = trends[key][side]
            if block and block["r2"] is not None:
                print(f"trend {key:22s} {side:9s}: increase {block['increase_pct']:5.1f} pp, r2 {block['r2']:.2f}")


def one_core_command(argv: list[str]) -> tuple[list[str], dict[str, str]] | None:
    """The command and environment that re-run ``bench`` on one core, or ``None`` if already there.

    BLAS sizes its thread pool when numpy is imported; pinning the running process to one
    core afterwards leaves two BLAS threads taking turns on it, which tripled the default
    method's time per trial (68 vs 20 ms measured here). So the benchmark re-launches
    itself pinned, with one BLAS thread, before numpy starts.
    """
    if os.environ.get(_PINNED) == "1" or not hasattr(os, "sched_setaffinity"):
        return None
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env[_PINNED] = "1"
    return [sys.executable, "-m", "estimation", "bench", *argv], env


_PINNED = "ACLPRESS_BENCH_ONE_CORE"


def pin_to_one_core() -> None:
    """Used as ``preexec_fn``: run the child on the first core this process may use."""
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def main(*, seed: int = 2018, small: bool = False, rates: list[float] | None = None) -> None:
    """Run the benchmark and print it (on one CPU core, as the targets are stated)."""
    for rate in rates or [8.0, 30.0]:
        print_report(bench_rate(rate, seed=seed, small=small))

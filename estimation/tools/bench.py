"""``python -m estimation bench``: both methods on both synthetic families, scored against the simulator's truth.

Per family (``tuning``: the constants were chosen on it; ``held_out``: other physics and
capture, never tuned on) and camera rate, it prints the paper's Table I against the true
series and the true counts (the machine's rule on the true track), beside the published
figures; per-trial peak force against the true peak; the normalised trends estimated, true and
measured; the share of patients whose estimated peak-force trend has the true sign; the ceiling
of the peak at the camera's rate (:mod:`estimation.tools.ceiling`); and timings on one core: per
trial with file reading, and the whole cohort.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from synth import CohortSpec, generate_cohort

from .. import build_result, estimate_kinematics, load_bundle, read_cohort
from ..cohort import CohortTrial, estimate_cohort
from ..methods import get_method
from .ceiling import cohort_ceiling
from .truth import Truth, score

PUBLISHED = {
    "displacement_accuracy_pct": 89.7,
    "force_accuracy_pct": 85.3,
    "reps_accuracy_pct": 97.4,
    "symmetry_accuracy_pct": 96.5,
}
METRICS = tuple(PUBLISHED)
SEEDS = {"tuning": 2018, "held_out": 4242}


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


def bench_family(family: str, camera_hz: float, *, small: bool) -> dict[str, object]:
    spec = CohortSpec.small(camera_hz=camera_hz) if small else CohortSpec(camera_hz=camera_hz)
    with tempfile.TemporaryDirectory(prefix="aclpress-bench-") as tmp:
        folder = Path(tmp)
        generate_cohort(folder, seed=SEEDS[family], spec=spec, family=family)
        truth = Truth.read(folder)
        report: dict[str, object] = {"family": family, "camera_hz": camera_hz}
        for method in ("paper", "default"):
            start = time.perf_counter()
            patients, trials = estimate_cohort(folder, method=method)
            report[f"{method}_cohort_s"] = time.perf_counter() - start
            report[method] = score(trials, truth, patients)
            if get_method(method).fits_machine:
                report[f"{method}_entered"] = score(on_entered_machine(trials), truth, patients)
            report[f"{method}_trial_ms"] = _per_trial_ms(folder, method)
        report["ceiling"] = cohort_ceiling(trials, truth, patients)
    return report


def _entered_result(trial: CohortTrial) -> dict[str, object]:
    return build_result(trial.data, trial.kinematics, machine=trial.data.trial.machine, measured=trial.measured)


def on_entered_machine(trials: list[CohortTrial]) -> list[CohortTrial]:
    """The trials' results again on the machine their trial.json enters: a clinic without force plates."""
    return [replace(t, fitted=None, result=_entered_result(t)) if t.kinematics is not None else t for t in trials]


def _fmt(value: float | None, width: int = 7) -> str:
    return f"{'-':>{width}s}" if value is None else f"{value:{width}.1f}"


def _print_trends(report: dict[str, object]) -> None:
    default = report["default"]
    for key in ("reps_normalized", "peak_force_normalized"):
        parts = []
        for label, block in (
            ("estimated", default["trends"][key]["estimated"]),
            ("true", default["trends"][key]["measured"]),
            ("measured", default["trends_measured"][key]["estimated"]),
        ):
            parts.append(f"{label} {block['increase_pct']:+5.1f} pp (r2 {block['r2']:.2f})" if block else f"{label} -")
        print(f"trend {key:22s}: " + ", ".join(parts))


def _print_change(label: str, scored: dict[str, object]) -> None:
    """The peak force's change against the truth (:func:`~estimation.tools.truth.change_figures`)."""
    for which, block in (("window peak", scored), ("repeatable", scored["repeatable"])):
        _print_change_block(f"{label}, {which}", block)


def _print_change_block(label: str, scored: dict[str, object]) -> None:
    change, peak = scored["change"], scored["peak_force"]
    parts = []
    for side in ("estimate", "plate"):
        found = change[side]
        if found:
            low, high = found["slope_interval"]
            parts.append(f"{side} slope {found['slope']:.2f} [{low:.2f}, {high:.2f}] r {found['correlation']:.2f}")
    mdc = ", ".join(
        f"{load} BW {m['estimate_pct']:.1f} / {m['plate_pct']:.1f} % (x{m['ratio']:.2f})"
        for load, m in change["mdc95"].items()
        if m["ratio"] is not None
    )
    trend = change["trend_error_pp"]
    print(
        f"change   {label:30s}: {'; '.join(parts)}; MDC95 estimate / plate {mdc}; "
        f"trend error {'-' if trend is None else f'{trend:+.1f}'} pp; |error| {peak['mean_abs_error_pct']:.1f} %"
        + (f", interval holds {peak['interval_coverage_pct']:.0f} %" if peak["interval_coverage_pct"] else "")
    )


def print_report(report: dict[str, object]) -> None:
    paper, default = report["paper"], report["default"]
    print(f"\n== {report['family']} family, camera {report['camera_hz']:g} Hz: {default['table1']['tests']} tests ==")
    print(f"{'against the truth':28s} {'published':>9s} {'paper':>7s} {'default':>7s} {'err ratio':>9s}")
    for key in METRICS:
        p, d = paper["table1"][key], default["table1"][key]
        ratio = (100 - d) / (100 - p) if p is not None and d is not None and p < 100 else None
        ratio_text = _fmt(None, 9) if ratio is None else f"{ratio:9.2f}"
        print(f"{key:28s} {PUBLISHED[key]:9.1f} {_fmt(p)} {_fmt(d)} {ratio_text}")
    for method in ("paper", "default"):
        peak = report[method]["peak_force"]
        coverage = peak["interval_coverage_pct"]
        print(
            f"{method:8s} peak force: mean |error| {peak['mean_abs_error_pct']:.1f} %, bias {peak['bias_pct']:+.1f} %, "
            f"correlation {peak['correlation']:.3f}"
            + (f", 95 % interval holds the truth {coverage:.1f} %" if coverage else "")
        )
    ceiling = report["ceiling"]
    trend = ceiling["trend"] if ceiling["trend"] and ceiling["trend"]["r2"] is not None else None
    print(
        f"ceiling  peak force (the true force low-passed at {report['camera_hz'] / 2:g} Hz, best line): "
        f"mean |error| {ceiling['mean_abs_error_pct']:.1f} %, correlation {ceiling['correlation']:.3f}"
        + (f", cohort trend {trend['increase_pct']:+.1f} pp (r2 {trend['r2']:.2f})" if trend else "")
    )
    _print_trends(report)
    for label, key in (("paper", "paper"), ("default, fitted", "default"), ("default, entered", "default_entered")):
        if key in report:
            _print_change(label, report[key])
    signs = default["patient_signs"]
    if signs["right_sign_pct"] is not None:
        print(
            f"patients whose peak-force trend has the true sign: {signs['right_sign_pct']:.0f} % of {signs['patients']}"
        )
    for method in ("paper", "default"):
        whole, numeric = report[f"{method}_trial_ms"]
        print(
            f"{method:8s}: {whole:.1f} ms per trial on one core with file reading ({numeric:.1f} ms numeric), "
            f"cohort run {report[f'{method}_cohort_s']:.1f} s"
        )


def one_core_command(argv: list[str]) -> tuple[list[str], dict[str, str]] | None:
    """The command and environment that re-run ``bench`` on one core, or ``None`` if already there.

    BLAS sizes its thread pool when numpy is imported; pinning the running process to one
    core afterwards leaves two BLAS threads taking turns on it, which tripled the default
    method's time per trial (68 vs 20 ms measured here). So the benchmark re-launches
    itself pinned, with one BLAS thread, before numpy starts.
    """
    if os.environ.get(_PINNED) == "1" or not hasattr(os, "sched_setaffinity"):
        return None
    return [sys.executable, "-m", "estimation", "bench", *argv], {**one_blas_thread(), _PINNED: "1"}


def one_blas_thread() -> dict[str, str]:
    """This process's environment with every BLAS library held to one thread (read when numpy starts)."""
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


_PINNED = "ACLPRESS_BENCH_ONE_CORE"


def pin_to_one_core() -> None:
    """Used as ``preexec_fn``: run the child on the first core this process may use."""
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def main(*, small: bool = False, rates: list[float] | None = None, families: list[str] | None = None) -> None:
    """Run the benchmark and print it (on one CPU core, as the targets are stated)."""
    for family in families or ["tuning", "held_out"]:
        for rate in rates or [8.0, 30.0]:
            print_report(bench_family(family, rate, small=small))

"""Command line: ``python -m estimation {run,cohort,fit-machine,keypoints,synth,bench,bench-pose,bench-long}``.

Exit status 0 on success, 2 for input the pipeline cannot use (the message names the
file, row and field), as a clinic's script can tell a bad file from a crash.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from .. import METHODS, InputError, estimate_kinematics, load_bundle, measure, run_trial
from ..force import FitSample, fit_machine
from ..io import video_bundle_keypoints, write_keypoints_csv


def _print_json(document: object) -> None:
    json.dump(document, sys.stdout, indent=1, allow_nan=False)
    sys.stdout.write("\n")


def _run(args: argparse.Namespace) -> None:
    result = run_trial(args.bundle, method=args.method, calibration=args.calibration)
    if args.json:
        _print_json(result)
        return
    accuracy = result["accuracy"]
    print(f"reps: {result['reps']['estimated']} estimated, {result['reps']['measured']} measured")
    peak = result["peak_force_n"]
    print(f"peak force: {peak['estimated']} N estimated, {peak['measured']} N measured")
    for key, value in accuracy.items():
        print(f"{key}: {value}")


def _cohort(args: argparse.Namespace) -> None:
    from .. import run_cohort  # noqa: PLC0415 - keeps `run` start-up light

    result = run_cohort(args.folder, method=args.method, fit_machine=not args.no_fit)
    if args.json:
        _print_json(result)
        return
    for key, value in result["table1"].items():
        print(f"{key}: {value}")
    for failure in result["failed"]:
        print(f"failed: {failure['path']}: {failure['error']}", file=sys.stderr)


def _fit_machine(args: argparse.Namespace) -> None:
    samples, base = [], None
    for bundle in args.bundles:
        data = load_bundle(bundle)
        if data.force_plate is None or data.trial.patient_mass_kg is None or data.trial.weight_mass_kg is None:
            raise InputError(
                "needs force_plate, patient_mass_kg and weight_mass_kg to fit a machine", file=f"{bundle}/trial.json"
            )
        kin = estimate_kinematics(data, method="default")
        measured = measure(kin, data)
        samples.append(
            FitSample(
                kin.track.acceleration_mps2,
                kin.track.velocity_mps,
                measured.force_n,
                data.trial.patient_mass_kg,
                data.trial.weight_mass_kg,
            )
        )
        base = base or data.trial.machine
    machine = fit_machine(samples, base)
    block = {"machine": machine.to_dict(), "fitted_from": [str(b) for b in args.bundles]}
    text = json.dumps(block, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    else:
        print(text)


def _keypoints(args: argparse.Namespace) -> None:
    keypoints = video_bundle_keypoints(args.bundle, calibration=args.calibration)
    write_keypoints_csv(args.out, keypoints.times, keypoints.views)
    found = {view: int(np.isfinite(arr[:, 0, 0]).sum()) for view, arr in keypoints.views.items()}
    print(f"wrote {args.out}: {keypoints.times.size} frames; hips found per view: {found}")


def _synth(args: argparse.Namespace) -> None:
    from synth import CohortSpec, generate_cohort  # noqa: PLC0415 - the simulator, outside the estimator

    if args.small and args.demo:
        raise SystemExit("error: choose --small or --demo, not both")
    size = CohortSpec.small if args.small else CohortSpec.demo if args.demo else CohortSpec
    spec = size(camera_hz=args.camera_hz)
    truth = generate_cohort(Path(args.out), seed=args.seed, spec=spec, family=args.family)
    print(f"wrote {len(truth['trials'])} trials to {args.out} (ground truth: {args.out}/ground_truth.json)")


def _bench(args: argparse.Namespace) -> None:
    from .bench import main as bench_main  # noqa: PLC0415
    from .bench import one_core_command, pin_to_one_core  # noqa: PLC0415

    relaunch = one_core_command(sys.argv[2:])
    if relaunch is not None:
        command, env = relaunch
        done = subprocess.run(command, env=env, preexec_fn=pin_to_one_core, check=False)
        if done.returncode:
            raise SystemExit(done.returncode)
        return
    bench_main(small=args.small, rates=args.camera_hz, families=args.family)


def _bench_pose(args: argparse.Namespace) -> None:
    from .bench_pose import main as bench_pose_main  # noqa: PLC0415

    bench_pose_main(
        wheel=args.sports2d_wheel,
        frames=args.frames,
        mediapipe_python=args.mediapipe_python,
        pose2sim_wheel=args.pose2sim_wheel,
    )


def _bench_long(args: argparse.Namespace) -> None:
    from .bench_long import main as bench_long_main  # noqa: PLC0415

    bench_long_main(durations=args.duration_s, camera_hz=args.camera_hz)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m estimation", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="estimate one trial bundle (folder or zip)")
    run.add_argument("bundle", type=Path)
    run.add_argument("--json", action="store_true", help="print the result document")
    run.add_argument("--method", choices=METHODS, default="default")
    run.add_argument("--calibration", type=Path, help="calibration to use when the bundle has none")
    run.set_defaults(handler=_run)

    cohort = sub.add_parser("cohort", help="Table I and trends of a cohort folder")
    cohort.add_argument("folder", type=Path)
    cohort.add_argument("--json", action="store_true")
    cohort.add_argument("--method", choices=METHODS, default="default")
    cohort.add_argument("--no-fit", action="store_true", help="default method: keep the stored machine parameters")
    cohort.set_defaults(handler=_cohort)

    fit = sub.add_parser("fit-machine", help="fit friction and moving-mass fraction from trials with a force plate")
    fit.add_argument("bundles", type=Path, nargs="+")
    fit.add_argument("--out", type=Path, help="write the machine block here (default: print)")
    fit.set_defaults(handler=_fit_machine)

    kp = sub.add_parser("keypoints", help="pose estimation on a bundle's videos, written as keypoints.csv")
    kp.add_argument("bundle", type=Path)
    kp.add_argument("--out", type=Path, required=True)
    kp.add_argument("--calibration", type=Path, help="calibration to use when the bundle has none")
    kp.set_defaults(handler=_keypoints)

    synth = sub.add_parser("synth", help="write a synthetic cohort folder")
    synth.add_argument("out", type=Path)
    synth.add_argument("--seed", type=int, default=0)
    synth.add_argument("--small", action="store_true", help="3 ACLR patients x 4 weeks + 2 controls")
    synth.add_argument("--demo", action="store_true", help="3 ACLR patients + 2 controls x the 12-week programme")
    synth.add_argument("--camera-hz", type=float, default=8.0)
    synth.add_argument("--family", choices=("tuning", "held_out"), default="tuning", help="docs/methods.md")
    synth.set_defaults(handler=_synth)

    bench = sub.add_parser("bench", help="paper vs default on both synthetic families, against the truth")
    bench.add_argument("--family", choices=("tuning", "held_out"), nargs="+", default=["tuning", "held_out"])
    bench.add_argument("--small", action="store_true")
    bench.add_argument("--camera-hz", type=float, nargs="+", default=[8.0, 30.0])
    bench.set_defaults(handler=_bench)
    pose = sub.add_parser("bench-pose", help="pose throughput on a 720p stereo recording (decode included)")
    pose.add_argument(
        "--sports2d-wheel",
        type=Path,
        default=Path.home() / ".cache" / "aclpress" / "wheels" / "sports2d-0.8.34-py3-none-any.whl",
    )
    pose.add_argument("--frames", type=int, default=2100)
    pose.add_argument(
        "--pose2sim-wheel",
        type=Path,
        default=Path.home() / ".cache" / "aclpress" / "wheels" / "pose2sim-0.10.49-py3-none-any.whl",
    )
    pose.add_argument("--mediapipe-python", type=Path, help="a python with mediapipe 0.10.14, for the comparison")
    pose.set_defaults(handler=_bench_pose)
    long = sub.add_parser("bench-long", help="one trial's time and memory as its recording grows")
    long.add_argument("--duration-s", type=float, nargs="+", default=[35.0, 120.0, 300.0, 600.0, 1200.0])
    long.add_argument("--camera-hz", type=float, default=30.0)
    long.set_defaults(handler=_bench_long)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.handler(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0

"""A processed trial as a C3D file (``GET /api/v1/trials/{id}/c3d/`` and the trial page's button).

The estimation core writes it (:func:`estimation.write_c3d`): the estimate's hips on the fitted rail
and the plausible raw triangulations as points, the camera's estimates with the trial's own encoder
and force plate as analog channels, and the repetitions as events.
"""

from __future__ import annotations

from pathlib import Path

from estimation import read_time_series, trial_channels, write_c3d

from .models import Trial
from .scratch import scratch_dir

#: Sensor file kinds and the column each log's values are in (docs/formats.md).
SENSORS = {"encoder": "counts", "force_plate": "force_n"}


def _sensor(trial: Trial, kind: str):
    stored = trial.files.filter(kind=kind).first()
    if stored is None:
        return None
    with stored.file.open("rb") as handle:
        return read_time_series(handle.read(), file=stored.name, value_column=SENSORS[kind])


def trial_c3d(trial: Trial) -> bytes:
    """The C3D bytes of the trial's current run.

    Raises
    ------
    ValueError
        The run predates per-frame joint positions (the sentence says to process it again).
    estimation.InputError
        A stored sensor log no longer reads (it names the file).
    """
    result = trial.current_run.document()
    times, points, analogs, events = trial_channels(
        result, encoder=_sensor(trial, "encoder"), force_plate=_sensor(trial, "force_plate")
    )
    with scratch_dir("c3d") as folder:
        path = Path(folder) / "trial.c3d"
        code = trial.session.patient.code
        write_c3d(
            path,
            point_times=times,
            points=points,
            analogs=analogs,
            events=events,
            description=f"{code} trial {trial.pk}",
        )
        return path.read_bytes()

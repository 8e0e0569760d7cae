"""Every estimation run of a trial: status, timestamps, error, log and result in one row."""

from __future__ import annotations

import json
import zlib

from django.db import models
from django.utils import timezone

from .records import Trial

#: The result document's bulky blocks, stored apart (``EstimationRun.series``): the time series and
#: the 3-D points are 85 % of a document's 66 kB, and only the trial page and the exports read them.
SERIES_BLOCKS = ("displacement", "force", "geometry")


class EstimationRun(models.Model):
    """One attempt to estimate a trial: status, timestamps, error and log in one place.

    The result document is kept in two parts: ``result``, everything but :data:`SERIES_BLOCKS`
    (a few kB, what lists and summaries read), and ``series``, those blocks as zlib-compressed
    JSON (about a third of their size). :meth:`document` puts the two together again; runs
    stored before the split hold their whole document in ``result``.
    """

    RUNNING, DONE, FAILED = "running", "done", "failed"
    STATUSES = [(s, s) for s in (RUNNING, DONE, FAILED)]

    trial = models.ForeignKey(Trial, on_delete=models.CASCADE, related_name="runs")
    pipeline_version = models.CharField(max_length=40)
    method = models.CharField(max_length=20, default="default")
    parameters = models.JSONField(default=dict)
    #: The machine's adopted dynamic-model fit this run used (``None``: the entered parameters).
    machine_fit = models.ForeignKey(
        "patients.MachineFit", on_delete=models.SET_NULL, null=True, blank=True, related_name="runs"
    )
    status = models.CharField(max_length=10, choices=STATUSES, default=RUNNING)
    started_at = models.DateTimeField(default=timezone.now)
    finished_at = models.DateTimeField(null=True, blank=True)
    host = models.CharField(max_length=255, blank=True)
    attempt = models.PositiveIntegerField(default=1)
    error = models.TextField(blank=True)
    log = models.TextField(blank=True)
    result = models.JSONField(null=True, blank=True)
    series = models.BinaryField(null=True, blank=True, editable=False)
    reps_estimated = models.IntegerField(null=True, blank=True)
    reps_measured = models.IntegerField(null=True, blank=True)
    peak_force_estimated_n = models.FloatField(null=True, blank=True)
    peak_force_measured_n = models.FloatField(null=True, blank=True)
    #: The estimated peak's 95 % interval, where the machine's calibration gives one.
    peak_force_low_n = models.FloatField(null=True, blank=True)
    peak_force_high_n = models.FloatField(null=True, blank=True)
    #: The repeatable peak (the interquartile mean of the counted repetitions' peaks), the plate's, and the
    #: estimate's 95 % interval where the machine's calibration gives one.
    repeatable_peak_estimated_n = models.FloatField(null=True, blank=True)
    repeatable_peak_measured_n = models.FloatField(null=True, blank=True)
    repeatable_peak_low_n = models.FloatField(null=True, blank=True)
    repeatable_peak_high_n = models.FloatField(null=True, blank=True)
    displacement_nrmse = models.FloatField(null=True, blank=True)
    force_nrmse = models.FloatField(null=True, blank=True)
    reps_error = models.FloatField(null=True, blank=True)

    class Meta:
        ordering = ["-started_at"]

    def __str__(self) -> str:
        return f"run {self.pk} of trial {self.trial_id} ({self.status})"

    def store_result(self, result: dict) -> None:
        """Keep the result document (:data:`SERIES_BLOCKS` compressed apart) and its summary columns."""
        self.result = {k: v for k, v in result.items() if k not in SERIES_BLOCKS}
        blocks = {k: result[k] for k in SERIES_BLOCKS if k in result}
        self.series = zlib.compress(json.dumps(blocks, separators=(",", ":")).encode(), 1)
        self.reps_estimated = result["reps"]["estimated"]
        self.reps_measured = result["reps"]["measured"]
        self.peak_force_estimated_n = result["peak_force_n"]["estimated"]
        self.peak_force_measured_n = result["peak_force_n"]["measured"]
        self.peak_force_low_n, self.peak_force_high_n = result["peak_force_n"].get("interval") or (None, None)
        # Optional in the result document: a run stored before it existed has none.
        repeatable = result.get("repeatable_peak_force_n") or {}
        self.repeatable_peak_estimated_n = repeatable.get("estimated")
        self.repeatable_peak_measured_n = repeatable.get("measured")
        self.repeatable_peak_low_n, self.repeatable_peak_high_n = repeatable.get("interval") or (None, None)
        self.displacement_nrmse = result["accuracy"]["displacement_nrmse"]
        self.force_nrmse = result["accuracy"]["force_nrmse"]
        self.reps_error = result["accuracy"]["reps_error"]

    def document(self) -> dict | None:
        """The whole result document of the contract (``GET /trials/{id}/results/``)."""
        if self.result is None or not self.series:
            return self.result
        return self.result | json.loads(zlib.decompress(bytes(self.series)))

"""A machine's fit in the platform: queued from the API or its page, adopted on evidence, used leave-one-patient-out."""

from __future__ import annotations

import io
from datetime import timedelta
from unittest import mock

import pytest
from django.core.management import CommandError, call_command
from django.test import Client
from django.utils import timezone

from estimation import Machine as CoreMachine
from estimation import MachineFit as CoreFit
from estimation import run_cohort
from estimation.machine_fit import HeldOutForce
from patients.models import AuditEvent, MachineFit, Patient
from sessions.dispatch import sweep_stale_runs
from sessions.models import Trial
from sessions.progress import cohort_summary
from sessions.tasks import fit_machine, process_trial


def _process_all(trials) -> None:
    for trial in trials:
        trial.queue()
        assert process_trial(trial.pk) == "done"
        trial.refresh_from_db()


@pytest.fixture()
def cohort_clinic(clinic_world, small_cohort):
    """The small cohort (5 patients, 50 instrumented trials) in clinic A on its machine, processed."""
    call_command("import_cohort", "Clinic A", str(small_cohort), "--no-queue", stdout=mock.Mock())
    _process_all(Trial.objects.all())
    return clinic_world


def _fit(world, user="owner") -> MachineFit:
    machine = world["machine_a"]
    with mock.patch("sessions.tasks.fit_machine.apply_async"):
        response = world["client"](world[user]).post(f"/api/v1/machines/{machine.pk}/fit/")
    assert response.status_code == 202, response.content
    assert fit_machine(response.json()["id"]) == "done"
    return MachineFit.objects.get(pk=response.json()["id"])


def test_only_a_clinic_admin_fits_and_another_clinic_gets_404(clinic_world) -> None:
    machine = clinic_world["machine_a"]
    for action in ("fit", "reprocess"):
        url = f"/api/v1/machines/{machine.pk}/{action}/"
        assert clinic_world["client"](clinic_world["colleague"]).post(url).status_code == 403
        assert clinic_world["client"](clinic_world["outsider"]).post(url).status_code == 404
    outsider = clinic_world["client"](clinic_world["outsider"])
    assert outsider.get(f"/api/v1/machines/{machine.pk}/fits/").status_code == 404
    page = Client()
    page.force_login(clinic_world["colleague"])
    assert page.post(f"/machines/{machine.pk}/fit/").status_code == 403
    page.force_login(clinic_world["outsider"])
    assert page.get(f"/machines/{machine.pk}/").status_code == 404
    assert page.post(f"/machines/{machine.pk}/reprocess/").status_code == 404


def test_it_fits_versions_adopts_on_evidence_and_audits(cohort_clinic) -> None:
    fit = _fit(cohort_clinic)
    patients = {str(p.pk) for p in Patient.objects.filter(clinic=cohort_clinic["clinic_a"], code__in=["P01", "C01"])}
    assert fit.version == 1 and len(fit.trial_ids) == 50 and patients <= set(fit.per_patient)
    assert fit.pooled is not None and set(fit.standard_error) >= {"friction_n", "moving_mass_fraction"}
    # The entered profile has no friction: the fit lowers the held-out error, so it is adopted.
    assert fit.nrmse_fitted < fit.nrmse_entered and fit.adopted
    cohort_clinic["machine_a"].refresh_from_db()
    assert cohort_clinic["machine_a"].adopted_fit == fit
    assert _fit(cohort_clinic).version == 2
    listed = cohort_clinic["client"](cohort_clinic["colleague"]).get(f"/api/v1/machines/{fit.machine_id}/fits/")
    assert [f["version"] for f in listed.json()] == [2, 1]
    assert AuditEvent.objects.filter(what=f"machine {fit.machine_id} fit queued").count() == 2
    assert AuditEvent.objects.filter(what=f"machine {fit.machine_id} fit v1 adopted").exists()
    page = Client()
    page.force_login(cohort_clinic["colleague"])
    html = page.get(f"/machines/{fit.machine_id}/").content.decode()
    assert "fit v2</strong>" in html and 'data-chart="chart-fit"' in html


def test_the_fit_machines_command_fits_here_and_queues_the_trials_again(cohort_clinic) -> None:
    """``make demo``'s step: the fit runs in the command's process, then the adopted fit's trials are re-queued."""
    out = io.StringIO()
    call_command("fit_machines", "Clinic A", "owner", stdout=out)
    fit = MachineFit.objects.get()
    assert fit.status == MachineFit.DONE and fit.adopted and len(fit.trial_ids) == 50
    assert "fit v1 adopted, 50 trials queued again" in out.getvalue()
    assert Trial.objects.filter(status=Trial.QUEUED).count() == 50
    assert AuditEvent.objects.filter(what=f"machine {fit.machine_id}: 50 trials queued again").exists()
    with pytest.raises(CommandError, match="administers no machine"):
        call_command("fit_machines", "Clinic A", "colleague")  # a therapist, not the clinic's admin


def test_a_fit_that_does_not_lower_the_held_out_error_is_not_adopted(clinic_world) -> None:
    fit = MachineFit.start(clinic_world["machine_a"], clinic_world["owner"])
    worse = HeldOutForce("1", "7", 0.10, 0.12, 1000.0, 990.0, 1020.0)
    found = CoreFit({"7": CoreMachine(friction_n=5.0)}, CoreMachine(friction_n=5.0), {}, [worse])
    fit.record(found, trial_ids=[1], log="")
    clinic_world["machine_a"].refresh_from_db()
    assert fit.status == MachineFit.DONE and not fit.adopted and clinic_world["machine_a"].adopted_fit is None


def test_a_second_fit_waits_for_the_first(clinic_world) -> None:
    machine = clinic_world["machine_a"]
    client = clinic_world["client"](clinic_world["owner"])
    with mock.patch("sessions.tasks.fit_machine.apply_async"):
        assert client.post(f"/api/v1/machines/{machine.pk}/fit/").status_code == 202
        assert client.post(f"/api/v1/machines/{machine.pk}/fit/").status_code == 409


def _estimates(trials) -> dict[int, tuple]:
    out = {}
    for trial in trials:
        trial.refresh_from_db()
        result = trial.current_run.document()
        out[trial.pk] = (
            result["force"]["estimated_n"],
            result["peak_force_n"]["estimated"],
            result["reps"]["estimated"],
        )
    return out


def _scramble_force_plate(trial: Trial) -> None:
    """Replace the stored plate log with nonsense: reversed and tripled."""
    stored = trial.files.get(kind="force_plate")
    lines = open(stored.file.path).read().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    forces = [3.0 * float(r[1]) for r in rows][::-1]
    text = lines[0] + "\n" + "".join(f"{r[0]},{f}\n" for r, f in zip(rows, forces, strict=True))
    with open(stored.file.path, "w") as handle:
        handle.write(text)


def test_reprocessed_trials_use_their_patients_fit_and_never_their_own_sensors(cohort_clinic) -> None:
    """Scramble P01's plates and fit again: P01's fit and P01's estimates stay bit for bit the same."""
    p01 = Patient.objects.get(clinic=cohort_clinic["clinic_a"], code="P01")
    first = _fit(cohort_clinic)
    with mock.patch("sessions.tasks.process_trial.apply_async"):
        response = cohort_clinic["client"](cohort_clinic["owner"]).post(
            f"/api/v1/machines/{first.machine_id}/reprocess/"
        )
    assert response.status_code == 202 and response.json() == {"queued": 50}
    assert set(Trial.objects.values_list("priority", flat=True)) == {9}  # behind new uploads
    own = list(Trial.objects.filter(session__patient=p01))
    _process_all(own)
    run = own[0].current_run
    assert run.machine_fit == first and own[0].machine_fit == first  # the trial records the version it used
    assert run.result["machine"]["friction_n"] == first.per_patient[str(p01.pk)]["friction_n"]
    before = _estimates(own)
    for trial in own:
        _scramble_force_plate(trial)
    second = _fit(cohort_clinic)
    assert second.per_patient[str(p01.pk)] == first.per_patient[str(p01.pk)]
    assert second.pooled != first.pooled  # P01's plates did enter everyone else's fit
    # Nonsense plates may well make the second fit lose on the held-out error; use it regardless.
    type(cohort_clinic["machine_a"]).objects.filter(pk=first.machine_id).update(adopted_fit=second)
    _process_all(own)
    assert own[0].current_run.machine_fit == second
    assert _estimates(own) == before


def test_the_platforms_cohort_summary_matches_the_command_line_once_the_fit_is_adopted(
    cohort_clinic, small_cohort
) -> None:
    _fit(cohort_clinic)
    _process_all(Trial.objects.all())
    platform = cohort_summary([cohort_clinic["clinic_a"].pk])
    command_line = run_cohort(small_cohort)
    for key, value in command_line["table1"].items():
        # The same core on the same trials; 0.2 points is the bound (rounding to 0.1 in the table).
        assert platform["table1"][key] == pytest.approx(value, abs=0.2), key
    for key in ("reps_normalized", "peak_force_normalized"):
        for side in ("estimated", "measured"):
            expected = command_line["trends"][key][side]["increase_pct"]
            assert platform["trends"][key][side]["increase_pct"] == pytest.approx(expected, abs=0.2), (key, side)


def test_the_sweeper_fails_a_fit_whose_worker_was_lost(clinic_world) -> None:
    fit = MachineFit.start(clinic_world["machine_a"], clinic_world["owner"])
    MachineFit.objects.filter(pk=fit.pk).update(status=MachineFit.RUNNING, created=timezone.now() - timedelta(hours=1))
    fresh = MachineFit.start(clinic_world["machine_a"], clinic_world["owner"])
    assert sweep_stale_runs() == 1
    fit.refresh_from_db()
    fresh.refresh_from_db()
    assert fit.status == MachineFit.FAILED and "worker stopped" in fit.error
    assert fresh.status == MachineFit.QUEUED  # not yet 30 minutes old

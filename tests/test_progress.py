"""Progress and cohort endpoints: the contract's documents from run summaries, scoped, in few queries."""

from __future__ import annotations

import csv
import datetime
import io

import pytest
from django.db.models import F
from django.test import Client

from estimation.trends import linear_trend
from patients.models import Patient
from sessions.criteria import default_peak, detectable_changes, peak_change_slopes
from sessions.models import EstimationRun, Session, Trial


def _trial(
    patient,
    week: int,
    leg: str,
    load: float,
    reps: tuple[int, int],
    peak: tuple[float, float],
    *,
    done: bool = True,
    errors: tuple[float, float, float] = (0.05, 0.1, 0.0),
) -> Trial:
    session, _ = Session.objects.get_or_create(
        patient=patient, week=week, defaults={"date": datetime.date(2026, 1, 5) + datetime.timedelta(weeks=week)}
    )
    trial = Trial.objects.create(session=session, leg=leg, load_fraction_bw=load, status=Trial.QUEUED)
    if done:
        run = EstimationRun.objects.create(
            trial=trial,
            pipeline_version="t",
            status="done",
            reps_estimated=reps[0],
            reps_measured=reps[1],
            peak_force_estimated_n=peak[0],
            peak_force_measured_n=peak[1],
            displacement_nrmse=errors[0],
            force_nrmse=errors[1],
            reps_error=errors[2],
        )
        Trial.objects.filter(pk=trial.pk).update(
            status=Trial.DONE, current_run=run, processed_at=datetime.datetime(2026, 2, 1, tzinfo=datetime.UTC)
        )
    return trial


@pytest.fixture()
def history(clinic_world):
    patient = clinic_world["patient_a"]  # ACLR, involved leg left
    for week, (est, meas) in enumerate([(10, 10), (12, 12), (12, 13)], start=1):
        _trial(patient, week, "left", 0.5, (est, meas), (900.0 + 50 * week, 910.0 + 50 * week))
        _trial(patient, week, "right", 0.5, (14, 14), (1100.0, 1110.0))
        _trial(patient, week, "left", 0.3, (15, 15), (700.0, 705.0))
    _trial(patient, 4, "left", 0.5, (0, 0), (0.0, 0.0), done=False)  # queued: week 4 is absent
    return patient


def test_progress_follows_the_contract(clinic_world, history) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    doc = owner.get(f"/api/v1/patients/{history.pk}/progress/").json()
    assert doc["involved_leg"] == "left" and doc["load_fraction_bw"] == 0.5
    assert [w["week"] for w in doc["weeks"]] == [1, 2, 3]
    week1 = doc["weeks"][0]
    assert week1["reps"] == {"estimated": 10, "measured": 10}
    assert week1["reps_normalized"]["estimated"] == pytest.approx(10 / 12, rel=1e-12)
    assert week1["reps_normalized"]["measured"] == pytest.approx(10 / 13, rel=1e-12)  # each by its own maximum
    assert week1["peak_force_normalized"]["estimated"] == pytest.approx(950 / 1050, rel=1e-12)
    assert week1["symmetry_pct"]["estimated"] == pytest.approx(100 * 10 / 14, rel=1e-12)  # eq. 4
    expected = linear_trend([1, 2, 3], [10 / 12, 1.0, 1.0])
    trend = doc["trend"]["reps_normalized"]["estimated"]
    assert trend["slope_per_week"] == pytest.approx(expected.slope_per_week, rel=1e-12)
    assert trend["r2"] == pytest.approx(expected.r2, rel=1e-12)
    assert trend["increase_ci_pct"] == pytest.approx(list(expected.increase_ci_pct), rel=1e-12)  # optional field


def test_progress_selects_load_and_leg_and_exports_csv(clinic_world, history) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    light = owner.get(f"/api/v1/patients/{history.pk}/progress/?load=0.3").json()
    assert [w["reps"]["estimated"] for w in light["weeks"]] == [15, 15, 15]
    assert light["weeks"][0]["symmetry_pct"]["estimated"] is None  # no right leg at 0.3
    right = owner.get(f"/api/v1/patients/{history.pk}/progress/?leg=right").json()
    assert right["leg"] == "right" and right["weeks"][0]["symmetry_pct"]["estimated"] == pytest.approx(100 * 10 / 14)
    response = owner.get(f"/api/v1/patients/{history.pk}/progress/?format=csv")
    assert response["Content-Type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.content.decode())))
    assert [r["week"] for r in rows] == ["1", "2", "3"] and rows[0]["reps_estimated"] == "10"
    assert owner.get(f"/api/v1/patients/{history.pk}/progress/?load=heavy").status_code == 400


def test_progress_and_summary_are_scoped(clinic_world, history) -> None:
    outsider = clinic_world["client"](clinic_world["outsider"])
    assert outsider.get(f"/api/v1/patients/{history.pk}/progress/").status_code == 404
    assert outsider.get(f"/api/v1/cohort/summary/?clinic={clinic_world['clinic_a'].pk}").status_code == 404
    assert outsider.get("/api/v1/cohort/summary/").json()["table1"]["tests"] == 0
    assert clinic_world["client"]().get("/api/v1/cohort/summary/").status_code == 401


def test_the_cohort_summary_is_table_one_of_the_clinic(clinic_world, history) -> None:
    owner = clinic_world["client"](clinic_world["owner"])
    doc = owner.get("/api/v1/cohort/summary/").json()
    table = doc["table1"]
    assert table["tests"] == 9
    assert table["displacement_accuracy_pct"] == pytest.approx(95.0)
    assert table["force_accuracy_pct"] == pytest.approx(90.0)
    # Symmetry sessions at 0.5: week 3 is 12/14 estimated vs 13/14 measured, the others agree.
    assert table["symmetry_accuracy_pct"] == pytest.approx(100 * (1 - (1 / 13) / 3))
    assert doc["trends"]["reps_normalized"]["estimated"]["weeks"] == [1, 2, 3]
    rows = list(csv.DictReader(io.StringIO(owner.get("/api/v1/cohort/summary/?format=csv").content.decode())))
    assert rows[0] == {"section": "table1", "metric": "tests", "week": "", "value": "9"}


@pytest.mark.parametrize("weeks", [3, 12])
def test_progress_takes_the_same_few_queries_for_any_number_of_weeks(
    clinic_world, django_assert_num_queries, weeks: int
) -> None:
    patient = clinic_world["patient_a"]
    for week in range(1, weeks + 1):
        _trial(patient, week, "left", 0.5, (10, 10), (900.0, 900.0))
        _trial(patient, week, "right", 0.5, (12, 12), (950.0, 950.0))
    owner = clinic_world["client"](clinic_world["owner"])
    # Cold: the caller's clinics, the patient, the cache key (trials', sessions' and patients' count and
    # latest change: the tests read it every time), the trials' summaries, the audit row.
    with django_assert_num_queries(7):
        assert len(owner.get(f"/api/v1/patients/{patient.pk}/progress/").json()["weeks"]) == weeks
    with django_assert_num_queries(6):  # warm: the document comes from the cache
        assert len(owner.get(f"/api/v1/patients/{patient.pk}/progress/").json()["weeks"]) == weeks


@pytest.mark.parametrize("weeks", [3, 12])
def test_the_patient_page_and_list_take_the_same_queries_for_any_number_of_weeks(
    clinic_world, client, django_assert_max_num_queries, django_assert_num_queries, weeks: int
) -> None:
    patient = clinic_world["patient_a"]
    for week in range(1, weeks + 1):
        _trial(patient, week, "left", 0.5, (10, 10), (900.0, 900.0))
        _trial(patient, week, "right", 0.5, (12, 12), (950.0, 950.0))
    client.force_login(clinic_world["owner"])
    with django_assert_max_num_queries(30):  # cold: the figures' inputs, a fixed number of narrow queries
        client.get(f"/patients/{patient.pk}/")
    # Warm: the login's session and user, the caller's clinics, the patient, the audit row and the cache
    # key (trials', sessions' and patients' count and latest change).
    with django_assert_num_queries(8):
        assert client.get(f"/patients/{patient.pk}/").status_code == 200
    client.get("/")
    # Warm list: session, user, the caller's clinics, the cache key (3), the threshold, the machines.
    with django_assert_num_queries(8):
        assert client.get("/").status_code == 200


@pytest.mark.parametrize("patients", [1, 6])
def test_the_summary_takes_the_same_few_queries_for_any_clinic_size(
    clinic_world, django_assert_num_queries, patients: int
) -> None:
    for k in range(patients):
        patient = Patient.objects.create(
            clinic=clinic_world["clinic_a"], code=f"Q{k}", group="aclr", involved_leg="left"
        )
        for week in (1, 2):
            _trial(patient, week, "left", 0.5, (10, 11), (900.0, 910.0))
    owner = clinic_world["client"](clinic_world["owner"])
    # Cold: the caller's clinics, the cache key (trials', sessions' and patients' count and latest change),
    # the summaries, the involved legs.
    with django_assert_num_queries(6):
        assert owner.get("/api/v1/cohort/summary/").json()["table1"]["tests"] == 2 * patients
    with django_assert_num_queries(4):  # warm: the caller's clinics and the cache key
        assert owner.get("/api/v1/cohort/summary/").json()["table1"]["tests"] == 2 * patients
    _trial(Patient.objects.get(code="Q0"), 3, "left", 0.5, (10, 11), (900.0, 910.0))
    assert owner.get("/api/v1/cohort/summary/").json()["table1"]["tests"] == 2 * patients + 1  # a change shows


def test_it_recomputes_the_cohort_summary_after_a_patient_edit(clinic_world) -> None:
    """Regression: the cache key ignored patients, so changing the involved leg left a stale trend."""
    patient = clinic_world["patient_a"]
    for week in (1, 2):
        _trial(patient, week, "left", 0.5, (10 + week, 10 + week), (800.0 + 100 * week, 800.0 + 100 * week))
        _trial(patient, week, "right", 0.5, (10, 10), (1000.0, 1000.0))
    owner = clinic_world["client"](clinic_world["owner"])
    before = owner.get("/api/v1/cohort/summary/").json()
    assert owner.patch(f"/api/v1/patients/{patient.pk}/", {"involved_leg": "right"}).status_code == 200
    after = owner.get("/api/v1/cohort/summary/").json()
    assert after["trends"] != before["trends"]


def test_the_audit_log_records_who_saw_what_and_only_admins_read_it(clinic_world, history) -> None:
    colleague = clinic_world["client"](clinic_world["colleague"])
    colleague.get(f"/api/v1/patients/{history.pk}/")
    colleague.get(f"/api/v1/patients/{history.pk}/progress/?format=csv")
    colleague.patch(f"/api/v1/patients/{history.pk}/", {"mass_kg": 80.0})
    events = clinic_world["client"](clinic_world["owner"]).get("/api/v1/audit/").json()["results"]
    assert [(e["user"], e["action"], e["patient_code"]) for e in events][:3] == [
        ("colleague", "change", "P01"),
        ("colleague", "export", "P01"),
        ("colleague", "view", "P01"),
    ]
    assert colleague.get("/api/v1/audit/").json()["count"] == 0  # a therapist, not a clinic admin
    assert clinic_world["client"](clinic_world["outsider"]).get("/api/v1/audit/").json()["count"] == 0


def test_a_calibrated_peaks_interval_reaches_the_progress_document_and_its_chart(clinic_world, client) -> None:
    """Where the machine's calibration gives a 95 % interval, the API carries it and the chart draws it."""
    patient = clinic_world["patient_a"]
    for week in (1, 2):
        trial = _trial(patient, week, "left", 0.5, (10, 10), (1000.0 * week, 1000.0 * week))
        EstimationRun.objects.filter(trial=trial).update(peak_force_low_n=900.0 * week, peak_force_high_n=1150.0 * week)
    owner = clinic_world["client"](clinic_world["owner"])
    weeks = owner.get(f"/api/v1/patients/{patient.pk}/progress/").json()["weeks"]
    assert weeks[0]["peak_force_n"]["interval"] == [900.0, 1150.0]
    # Normalised by the best week's estimate (2000 N): the interval divides alike.
    assert weeks[0]["peak_force_normalized"]["interval"] == pytest.approx([0.45, 0.575], rel=1e-12)
    client.force_login(clinic_world["owner"])
    page = client.get(f"/patients/{patient.pk}/?peak=window").content.decode()
    assert '"error_y"' in page and '"arrayminus"' in page


def test_the_patient_list_shows_where_each_patient_stands(clinic_world, client) -> None:
    """LSI = involved / uninvolved x 100 in the latest week with both legs, against the clinic's threshold."""
    patient = clinic_world["patient_a"]  # involved leg: left; the clinic's threshold: 90 %
    Patient.objects.filter(pk=patient.pk).update(surgery_date=datetime.date.today() - datetime.timedelta(weeks=10))
    for week, left_reps, left_peak in ((1, 8, 800.0), (2, 9, 900.0), (3, 8, 950.0)):
        _trial(patient, week, "left", 0.5, (left_reps, left_reps), (left_peak, left_peak))
        _trial(patient, week, "right", 0.5, (10, 10), (1000.0, 1000.0))
    _trial(patient, 3, "left", 0.3, (2, 2), (100.0, 100.0))  # another load: not the reference
    other = Patient.objects.create(clinic=clinic_world["clinic_a"], code="P02", group="aclr", involved_leg="right")
    _trial(other, 1, "right", 0.5, (10, 10), (1000.0, 1000.0))
    _trial(other, 1, "left", 0.5, (10, 10), (1000.0, 1000.0))
    # Both peaks alike, so the list's LSI reads the same whichever peak the clinic charts.
    EstimationRun.objects.update(
        repeatable_peak_estimated_n=F("peak_force_estimated_n"), repeatable_peak_measured_n=F("peak_force_measured_n")
    )
    client.force_login(clinic_world["owner"])
    page = client.get("/?sort=lsi_reps").content.decode()
    assert '<span class="lsi short">80 %</span> <span class="muted">wk 3</span>' in page  # 8 / 10 reps
    assert '<span class="lsi meets">95 %</span>' in page  # 950 / 1000 N
    assert "rising" in page and "<td>10</td>" in page  # peaks 800 -> 950; ten weeks since surgery
    assert page.index(">P01<") < page.index(">P02<")  # 80 % sorts before 100 %
    assert client.get("/?sort=code").status_code == 200 and client.get("/?sort=nonsense").status_code == 200


def test_the_patient_list_puts_who_needs_attention_first(clinic_world, client) -> None:
    """A plateau short of the threshold, or a failed trial, sorts before a patient who is rising."""
    rising = Patient.objects.create(clinic=clinic_world["clinic_a"], code="A01", group="aclr", involved_leg="left")
    plateau = Patient.objects.create(clinic=clinic_world["clinic_a"], code="Z01", group="aclr", involved_leg="left")
    for week in (1, 2, 3):
        for patient, left_peak in ((rising, 700.0 + 100 * week), (plateau, 700.0)):
            _trial(patient, week, "left", 0.5, (8, 8), (left_peak, left_peak))
            _trial(patient, week, "right", 0.5, (10, 10), (1000.0, 1000.0))
    EstimationRun.objects.update(repeatable_peak_estimated_n=F("peak_force_estimated_n"))
    client.force_login(clinic_world["owner"])
    page = client.get("/").content.decode()
    assert page.index(">Z01<") < page.index(">A01<")  # the default sort: attention first, then the code
    assert "short of 90 % and not rising" in page
    Trial.objects.filter(session__patient=rising).first().fail("the calibration did not match the videos")
    page = client.get("/").content.decode()
    assert "1 trial failed" in page and page.index(">A01<") < page.index(">Z01<")  # both need it: by code


def test_the_patient_page_gives_the_criteria_and_the_clinics_mdc(clinic_world, client) -> None:
    """LSI per week, the first week at the threshold, and MDC95 from the stable legs' week-to-week noise."""
    patient = clinic_world["patient_a"]  # involved left; threshold 90 %
    control = Patient.objects.create(clinic=clinic_world["clinic_a"], code="C01", group="control")
    right_peaks = (1000.0, 1010.0, 990.0, 1000.0)  # the uninvolved leg: differences +10, -20, +10
    for week, (left_reps, left_peak) in enumerate(((7, 700.0), (8, 850.0), (9, 920.0), (10, 980.0)), start=1):
        _trial(patient, week, "left", 0.5, (left_reps, left_reps), (left_peak, left_peak))
        _trial(patient, week, "right", 0.5, (10, 10), (right_peaks[week - 1], right_peaks[week - 1]))
        for leg in ("left", "right"):
            _trial(control, week, leg, 0.5, (10, 10), (right_peaks[week - 1], right_peaks[week - 1]))
    client.force_login(clinic_world["owner"])
    page = client.get(f"/patients/{patient.pk}/?peak=window").content.decode()
    assert "Return-to-sport criteria" in page
    assert '<span class="lsi meets">98 %</span> (week 4, 2 Feb 2026)' in page  # 980 / 1000 N
    assert '<span class="lsi meets">100 %</span> (week 4, 2 Feb 2026)' in page  # 10 / 10 repetitions
    # Peak: 70, 84, 93, 98 %; repetitions 70, 80, 90, 100 %: both meet 90 % from week 3 on.
    assert page.count("<td>met since week 3</td>") == 2
    # Three stable legs, each with differences +10, -20, +10 (mean 0): SEM^2 = 3 x 600 / (2 x (9 - 3)) = 150,
    # MDC95 = 1.96 x sqrt(2) x sqrt(150) = 33.9 N.
    assert "34 N (3 legs)" in page
    assert "beyond MDC" in page  # week 2's +150 N is beyond 34 N


def test_the_patient_page_says_which_trend_cannot_be_read_yet(clinic_world, history) -> None:
    # The history's repetitions (10, 12, 12 of 12) over three weeks have an interval on one degree of
    # freedom that spans zero; its peak forces (950, 1000, 1050 N) lie on a line, so their interval
    # is the increase itself and the trend can be read.
    browser = Client()
    browser.force_login(clinic_world["owner"])
    page = browser.get(f"/patients/{history.pk}/").content.decode()
    sentence = page.split("No change can be read yet from these weeks in ")[1].split("</p>")[0]
    assert sentence.startswith("repetitions (+16.7 pp (95 % CI ")
    assert "peak force" not in sentence


def _repeatable(trial: Trial, estimated: float, measured: float) -> None:
    EstimationRun.objects.filter(trial=trial).update(
        repeatable_peak_estimated_n=estimated, repeatable_peak_measured_n=measured
    )


def test_the_mdc_is_per_load_with_the_plates_beside_it(clinic_world, client) -> None:
    """MDC95 per load from the stable legs (not pooled across loads), the plate's beside the camera's."""
    patient = clinic_world["patient_a"]  # involved left: the right leg is stable
    # At 50 % BW the window peak's estimate moves +-40 N about a steady plate that moves +-10 N: ratio 4. The
    # repeatable peak moves +-10 N against the plate's +-10 N: ratio 1. At 30 % BW both stay still but for +-1 N.
    window = ((1000.0, 1000.0), (1040.0, 1010.0), (960.0, 990.0), (1000.0, 1000.0))
    repeatable = ((800.0, 800.0), (810.0, 810.0), (790.0, 790.0), (800.0, 800.0))
    for week in range(1, 5):
        for leg in ("left", "right"):
            trial = _trial(patient, week, leg, 0.5, (10, 10), window[week - 1])
            _repeatable(trial, *repeatable[week - 1])
            low = _trial(patient, week, leg, 0.3, (10, 10), (500.0 + (week % 2), 500.0 + (week % 2)))
            _repeatable(low, 400.0 + (week % 2), 400.0 + (week % 2))
    client.force_login(clinic_world["owner"])
    page = client.get(f"/patients/{patient.pk}/?peak=repeatable").content.decode()
    assert '<option value="repeatable" selected>' in page
    # One stable leg, differences +10, -20, +10 (mean 0): SEM^2 = 600 / (2 x (3 - 1)) = 150, MDC95 = 33.9 N,
    # for the repeatable peak's estimate and for its plate alike.
    assert "MDC95 at 50 % body weight: 34 N (1 legs); the force plate's own on the same legs 34 N" in page
    # The window peak: differences +40, -80, +40: SEM^2 = 9600 / 4 = 2400, MDC95 = 135.8 N.
    page = client.get(f"/patients/{patient.pk}/?peak=window").content.decode()
    assert "MDC95 at 50 % body weight: 136 N (1 legs); the force plate's own on the same legs 34 N" in page
    # At 30 % BW the differences are -1, +1, -1 (mean -1/3): SEM^2 = (4/9 + 16/9 + 4/9) / 4 = 2/3, MDC95 = 2.3 N.
    page = client.get(f"/patients/{patient.pk}/?peak=window&load=0.3").content.decode()
    assert "MDC95 at 30 % body weight: 2 N (1 legs)" in page


def test_a_window_peak_whose_change_is_shrunk_is_not_the_default(clinic_world, client) -> None:
    """Regression: the default was the peak whose MDC95 is the lower relative to the plate's, and a peak read
    shrunk has a small MDC95 because it is shrunk: the demo charted the window peak at 30 % of its value."""
    patient = clinic_world["patient_a"]
    # The window peak's estimate moves a quarter as far as its plate; the repeatable peak's as far.
    window = ((1000.0, 1000.0), (1010.0, 1040.0), (990.0, 960.0), (1000.0, 1000.0))
    repeatable = ((800.0, 800.0), (820.0, 820.0), (780.0, 780.0), (800.0, 800.0))
    for week in range(1, 5):
        for leg in ("left", "right"):
            trial = _trial(patient, week, leg, 0.5, (10, 10), window[week - 1])
            _repeatable(trial, *repeatable[week - 1])
    changes = detectable_changes([patient.clinic_id])
    # MDC95 33.9 N of 1,000 against 67.8 N of 800 (the stable right leg; the formula as above).
    assert changes["peak_force_n"].relative_mdc95 == pytest.approx(33.94 / 1000, rel=1e-3)
    assert changes["repeatable_peak_n"].relative_mdc95 == pytest.approx(67.88 / 800, rel=1e-3)
    slopes = peak_change_slopes([patient.clinic_id])
    # Log deviations: log(1.01) on log(1.04) and so on, a quarter to within the logs' curvature.
    assert slopes["window"] == pytest.approx(0.25, abs=0.01) and slopes["repeatable"] == pytest.approx(1.0, rel=1e-9)
    assert default_peak(changes) == "window"  # by its share alone, 3.4 % against 8.5 %
    assert default_peak(changes, slopes) == "repeatable"  # 13.6 % of the plate's change against 8.5 %
    client.force_login(clinic_world["owner"])
    assert '<option value="repeatable" selected>' in client.get(f"/patients/{patient.pk}/").content.decode()


def test_the_progress_endpoint_charts_the_repeatable_peak_when_asked(clinic_world) -> None:
    patient = clinic_world["patient_a"]
    for week in (1, 2, 3):
        _repeatable(_trial(patient, week, "left", 0.5, (10, 10), (1000.0, 1000.0)), 700.0 + 10 * week, 705.0)
    owner = clinic_world["client"](clinic_world["owner"])
    url = f"/api/v1/patients/{patient.pk}/progress/"
    default = owner.get(url).json()
    assert default["peak"] == "window" and default["weeks"][0]["peak_force_n"]["estimated"] == 1000.0
    chosen = owner.get(url + "?peak=repeatable").json()
    assert chosen["peak"] == "repeatable"
    assert [w["peak_force_n"]["estimated"] for w in chosen["weeks"]] == [710.0, 720.0, 730.0]
    assert chosen["trend"]["peak_force_normalized"]["estimated"]["increase_pct"] == pytest.approx(
        100 * 20 / 730, rel=1e-9
    )
    response = owner.get(url + "?peak=largest")
    assert response.status_code == 400 and "peak" in response.json()["errors"]

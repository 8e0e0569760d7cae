"""Pages: login required, clinic scoping (404), charts and tables rendered, upload errors by the field."""

from __future__ import annotations

import gzip
import json
import shutil

import numpy as np
import plotly
import pytest
from django.test import Client

from patients.models import Machine
from sessions.bundles import import_path
from sessions.charts import geometry_figure, to_json
from sessions.models import Trial
from sessions.tasks import process_trial
from sessions.views import repetition_rows
from tests.conftest import zip_folder


def _client(user) -> Client:
    client = Client()
    client.force_login(user)
    return client


@pytest.fixture()
def done_trial(clinic_world, trial_bundle) -> Trial:
    trial = import_path(clinic_world["session_a"], trial_bundle, machine=clinic_world["machine_a"])
    trial.queue()
    process_trial(trial.pk)
    trial.refresh_from_db()
    return trial


def test_every_page_needs_a_login(clinic_world, done_trial) -> None:
    for path in (
        "/",
        f"/patients/{clinic_world['patient_a'].pk}/",
        f"/trials/{done_trial.pk}/",
        "/cohort/",
        "/upload/",
    ):
        response = Client().get(path)
        assert response.status_code == 302 and response["Location"].startswith("/accounts/login/"), path


def test_another_clinics_pages_answer_404(clinic_world, done_trial) -> None:
    outsider = _client(clinic_world["outsider"])
    for path in (f"/patients/{clinic_world['patient_a'].pk}/", f"/trials/{done_trial.pk}/"):
        assert outsider.get(path).status_code == 404, path
    assert outsider.post(f"/trials/{done_trial.pk}/rerun/").status_code == 404
    assert b"P01" not in outsider.get("/").content


def test_the_patient_page_shows_the_charts_and_the_formula(clinic_world, done_trial) -> None:
    page = _client(clinic_world["colleague"]).get(f"/patients/{clinic_world['patient_a'].pk}/").content.decode()
    for chart in ("chart-reps", "chart-force", "chart-symmetry"):
        assert f'data-chart="{chart}"' in page
    assert "100 x min(reps right, reps left) / max(reps right, reps left)" in page
    assert f"/static/plotly-{plotly.__version__}/plotly.min.js" in page  # served by the project, no CDN


def test_the_trial_page_shows_results_and_repetitions(clinic_world, done_trial) -> None:
    page = _client(clinic_world["owner"]).get(f"/trials/{done_trial.pk}/").content.decode()
    assert 'data-chart="chart-displacement"' in page and 'data-chart="chart-force"' in page
    assert "Peak velocity m/s" in page and "Re-run the estimation" in page  # the owner is the clinic's admin
    # Results lead: the numbers, the charts and the repetitions come before the quality details and the admin action.
    assert page.index("Repetitions (est. / meas.)") < page.index('data-chart="chart-displacement"')
    assert (
        page.index('data-chart="chart-force"') < page.index("Peak velocity m/s") < page.index("Quality and processing")
    )
    assert page.index("Quality and processing") < page.index("Re-run the estimation")
    quality = done_trial.current_run.document()["quality"]
    assert ("Shared image motion taken out" in page) == (quality.get("shared_image_motion_px") is not None)
    # The synthetic trial tracks both hips with its foot seen: its depth reading is shown.
    assert quality["rail_depth_m"] > 0 and f"{quality['rail_depth_m']:.2f} m from the camera" in page


def test_the_hip_cloud_is_loaded_only_when_asked_for(clinic_world, done_trial) -> None:
    """Regression: the WebGL cloud drew before anything else, and the page took 4-5 s to load."""
    colleague = _client(clinic_world["colleague"])
    page = colleague.get(f"/trials/{done_trial.pk}/").content.decode()
    assert 'data-chart="chart-geometry"' not in page and "Show the hip's 3-D point cloud" in page
    figure = colleague.get(f"/trials/{done_trial.pk}/geometry.json").json()
    assert figure["data"][0]["type"] == "scatter3d" and figure["data"][1]["name"] == "rail line"
    assert _client(clinic_world["outsider"]).get(f"/trials/{done_trial.pk}/geometry.json").status_code == 404


def test_only_a_clinic_admin_is_offered_and_allowed_the_rerun(clinic_world, done_trial) -> None:
    colleague = _client(clinic_world["colleague"])  # a therapist of the same clinic
    assert "Re-run the estimation" not in colleague.get(f"/trials/{done_trial.pk}/").content.decode()
    assert colleague.post(f"/trials/{done_trial.pk}/rerun/").status_code == 403
    assert _client(clinic_world["owner"]).post(f"/trials/{done_trial.pk}/rerun/").status_code == 302


def test_each_repetition_is_listed_once_with_one_status() -> None:
    """Regression: a counted repetition on a short range read "counted: yes" beside the flag "incomplete"."""
    rows = repetition_rows(
        [
            {"range_m": 0.40, "counted": True, "flags": []},
            {"range_m": 0.30, "counted": True, "flags": ["incomplete", "slam"]},
            {"range_m": 0.05, "counted": False, "flags": ["incomplete"]},
        ]
    )
    assert [r["status"] for r in rows] == [
        "counted",
        "counted, short range (75 % of the set's best)",
        "not counted: the sled did not cross its mean on the way down (the machine's rule)",
    ]
    assert rows[1]["notes"] == ["slammed: a fast catch"] and rows[2]["notes"] == []


def test_the_trial_page_names_the_feet_the_shared_motion_was_read_off(clinic_world, done_trial) -> None:
    owner, run = _client(clinic_world["owner"]), done_trial.current_run
    for joints, words in (
        (["ankle_left", "ankle_right"], "read off both feet, which stood still (ankle_left and ankle_right)"),
        ([f"ankle_{done_trial.leg}"], "read off the working foot on the plate"),
        ([f"ankle_{'left' if done_trial.leg == 'right' else 'right'}"], "read off the resting foot (ankle_"),
        (None, "read off the working foot on the plate"),  # a result stored before the field existed
    ):
        quality = {**run.result["quality"], "shared_image_motion_px": 2.5, "shared_image_motion_joints": joints}
        run.result = {**run.result, "quality": {k: v for k, v in quality.items() if v is not None}}
        run.save(update_fields=["result"])
        assert words in owner.get(f"/trials/{done_trial.pk}/").content.decode()


def test_the_trial_page_says_when_the_peak_is_not_calibrated(clinic_world, done_trial) -> None:
    """A peak without the force plates' calibration is the smoothed force's largest value, which reads low."""
    owner = _client(clinic_world["owner"])
    assert done_trial.current_run.document()["machine"]["peak_model"] is None  # one trial: nothing to fit on
    assert "Not calibrated on force plates" in owner.get(f"/trials/{done_trial.pk}/").content.decode()
    run = done_trial.current_run
    run.result = {**run.result, "machine": {**run.result["machine"], "peak_model": [0.0, 1.2, 0.0, 0.0, 0.0]}}
    run.save(update_fields=["result"])
    assert "Not calibrated on force plates" not in owner.get(f"/trials/{done_trial.pk}/").content.decode()


def test_the_trial_page_shows_the_repeatable_peak_beside_the_paper_peak(clinic_world, done_trial) -> None:
    owner, run = _client(clinic_world["owner"]), done_trial.current_run
    block = run.document()["repeatable_peak_force_n"]
    page = owner.get(f"/trials/{done_trial.pk}/").content.decode()
    assert f"Repeatable peak N (est. / meas.)</th><td>{block['estimated']:.0f}" in page
    assert "read through the machine's calibration curve" not in page  # one trial: no curve fitted
    run.result = {
        **run.result,
        "repeatable_peak_force_n": {"estimated": 1500.4, "measured": 1480.0, "interval": [1400.0, 1610.0]},
    }
    run.save(update_fields=["result"])
    page = owner.get(f"/trials/{done_trial.pk}/").content.decode()
    assert "1500 (95 % interval 1400 - 1610) / 1480" in page and "read through the machine's calibration curve" in page


def test_the_cohort_dashboard_shows_table_one(clinic_world, done_trial) -> None:
    page = _client(clinic_world["owner"]).get("/cohort/").content.decode()
    assert "Number of tests</th><td>1</td>" in page


def test_an_upload_error_is_shown_next_to_the_field(clinic_world, trial_bundle, tmp_path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(trial_bundle, bad)
    (bad / "force_plate.csv").write_text("time_s,force_n\n0,1\n1,oops\n")
    with open(zip_folder(bad, tmp_path / "bad.zip"), "rb") as handle:
        response = _client(clinic_world["owner"]).post(
            "/upload/advanced/",
            {"patient": clinic_world["patient_a"].pk, "week": 2, "date": "2026-01-12", "bundle": handle},
        )
    assert response.status_code == 200
    assert "force_plate.csv row 2: force_n: &#x27;oops&#x27; is not a number" in response.content.decode()
    assert Trial.objects.count() == 0


def test_patients_and_machines_are_managed_with_validated_forms(clinic_world, trial_bundle) -> None:
    owner = _client(clinic_world["owner"])
    created = owner.post(
        "/patients/new/",
        {
            "clinic": clinic_world["clinic_a"].pk,
            "code": "P02",
            "group": "aclr",
            "sex": "unknown",
            "involved_leg": "right",
        },
    )
    assert created.status_code == 302
    duplicate = owner.post(
        "/patients/new/", {"clinic": clinic_world["clinic_a"].pk, "code": "P02", "group": "control", "sex": "unknown"}
    )
    assert "already exists" in duplicate.content.decode() or "unique" in duplicate.content.decode().lower()
    no_leg = owner.post(
        "/patients/new/", {"clinic": clinic_world["clinic_a"].pk, "code": "P03", "group": "aclr", "sex": "unknown"}
    )
    assert "an ACLR patient needs the involved leg" in no_leg.content.decode()
    foreign = owner.post(
        "/patients/new/", {"clinic": clinic_world["clinic_b"].pk, "code": "X1", "group": "control", "sex": "unknown"}
    )
    assert "Select a valid choice" in foreign.content.decode()
    assert _client(clinic_world["outsider"]).get(f"/patients/{clinic_world['patient_a'].pk}/edit/").status_code == 404
    machine = clinic_world["machine_a"]
    fields = {
        "name": "MD-122",
        "sled_mass_kg": 32,
        "pulley_inertia_kgm2": 0.015,
        "r1_m": 0.045,
        "r2_m": 0.09,
        "alpha_deg": 20,
        "beta_deg": 15,
        "encoder_counts_per_rev": 40000,
        "friction_n": 0,
        "viscous_ns_per_m": 0,
        "moving_mass_fraction": 1,
    }
    with open(trial_bundle / "keypoints.csv", "rb") as wrong:
        bad = owner.post(f"/machines/{machine.pk}/", {**fields, "calibration_upload": wrong})
    assert "unknown calibration format" in bad.content.decode()
    with open(trial_bundle / "calibration.conf", "rb") as good:
        assert owner.post(f"/machines/{machine.pk}/", {**fields, "calibration_upload": good}).status_code == 302
    machine.refresh_from_db()
    assert len(machine.calibration_sha256) == 64
    assert machine.pose_regions == {}  # no edge given: no region
    assert _client(clinic_world["outsider"]).get(f"/machines/{machine.pk}/").status_code == 404


def test_the_machine_page_is_a_form_with_units_and_pixel_regions(clinic_world, trial_bundle) -> None:
    """Regression: the machine page showed raw names ("Friction n") and a JSON textarea for the pose regions."""
    owner, machine = _client(clinic_world["owner"]), clinic_world["machine_a"]
    page = owner.get(f"/machines/{machine.pk}/").content.decode()
    assert "Dry friction (N)" in page and "Viscous damping (N s/m)" in page and "Friction n" not in page
    assert "<textarea" not in page and "left camera: machine region, left edge (px)" in page
    fields = {"name": machine.name, **{f: getattr(machine, f) for f in Machine.PARAMETERS}}
    edges = {"region_left_x0": 10, "region_left_y0": 20, "region_left_x1": 600, "region_left_y1": 700}
    assert owner.post(f"/machines/{machine.pk}/", {**fields, **edges}).status_code == 302
    machine.refresh_from_db()
    assert machine.pose_regions == {"left": [10, 20, 600, 700]}
    half = owner.post(f"/machines/{machine.pk}/", {**fields, "region_right_x0": 5})
    assert "give all four edges of the right camera region, or none" in half.content.decode()
    backwards = owner.post(f"/machines/{machine.pk}/", {**fields, **edges, "region_left_x1": 5})
    assert backwards.status_code == 200 and "error" in backwards.content.decode()
    machine.refresh_from_db()
    assert machine.pose_regions == {"left": [10, 20, 600, 700]}  # nothing stored from a refused form


def test_the_tables_export_as_csv(clinic_world, done_trial) -> None:
    owner = _client(clinic_world["owner"])
    reps = owner.get(f"/trials/{done_trial.pk}/repetitions.csv")
    assert reps["Content-Type"].startswith("text/csv")
    lines = reps.content.decode().splitlines()
    assert lines[0].startswith("repetition,start_s,end_s,duration_s,range_m")
    assert len(lines) - 1 == len(done_trial.current_run.result["repetitions"])
    patients = owner.get("/?format=csv").content.decode().splitlines()
    assert patients[0] == "code,group,involved_leg,last_session,trials_done,in_progress,failed"
    assert patients[1].startswith("P01,aclr,left,")
    assert _client(clinic_world["outsider"]).get(f"/trials/{done_trial.pk}/repetitions.csv").status_code == 404


def test_the_upload_page_takes_single_files_too(clinic_world, trial_bundle) -> None:
    names = {
        "trial_json": "trial.json",
        "calibration": "calibration.conf",
        "keypoints": "keypoints.csv",
        "encoder": "encoder.csv",
        "force_plate": "force_plate.csv",
    }
    handles = {k: open(trial_bundle / v, "rb") for k, v in names.items()}
    try:
        response = _client(clinic_world["owner"]).post(
            "/upload/advanced/", {"patient": clinic_world["patient_a"].pk, "week": 3, "date": "2026-01-19", **handles}
        )
    finally:
        for handle in handles.values():
            handle.close()
    assert response.status_code == 302 and Trial.objects.count() == 1
    empty = _client(clinic_world["owner"]).post(
        "/upload/advanced/", {"patient": clinic_world["patient_a"].pk, "week": 3, "date": "2026-01-19"}
    )
    assert "send a bundle zip, or trial.json and its files" in empty.content.decode()


def test_sessions_are_created_and_edited_with_a_validated_form(clinic_world) -> None:
    owner = _client(clinic_world["owner"])
    patient = clinic_world["patient_a"]
    assert owner.post(f"/patients/{patient.pk}/sessions/new/", {"date": "2026-02-02", "week": 0}).status_code == 200
    response = owner.post(f"/patients/{patient.pk}/sessions/new/", {"date": "2026-02-02", "week": 5, "notes": "ok"})
    assert response.status_code == 302 and patient.sessions.filter(week=5).exists()
    session = clinic_world["session_a"]
    edited = owner.post(
        f"/patients/{patient.pk}/sessions/{session.pk}/", {"date": "2026-01-06", "week": 1, "body_mass_kg": 79.0}
    )
    assert edited.status_code == 302
    session.refresh_from_db()
    assert session.body_mass_kg == 79.0
    outsider = _client(clinic_world["outsider"])
    assert outsider.get(f"/patients/{patient.pk}/sessions/{session.pk}/").status_code == 404
    # Another clinic's patient's id with one's own session's id: still 404.
    assert outsider.get(f"/patients/{clinic_world['patient_b'].pk}/sessions/{session.pk}/").status_code == 404


def test_the_hip_cloud_is_framed_to_the_data_not_to_a_far_outlier() -> None:
    """Regression: one triangulation outlier 15 m away set the axes, and the cloud was a dot."""
    rng = np.random.default_rng(3)
    along = rng.uniform(0.0, 0.3, 40)  # few points: a percentile frame would still reach for the outlier
    cloud = np.column_stack([0.1 + along, 0.4 + 0.5 * along, 2.0 + rng.normal(0, 0.003, 40)])
    points = np.vstack([cloud, [[0.2, 0.5, 15.0]]])
    figure = geometry_figure(
        {"points_m": points.tolist(), "line": {"origin_m": [0.1, 0.4, 2.0], "direction": [0.89, 0.45, 0.0]}}
    )
    scene = figure.layout["scene"]
    for axis, column in (("xaxis", 0), ("yaxis", 1), ("zaxis", 2)):
        low, high = scene[axis]["range"]
        assert low <= cloud[:, column].min() and cloud[:, column].max() <= high  # the whole cloud is in frame
        assert high - low < 1.0  # and framed to it: the cloud spans 0.3 m at most
    assert "1 far outliers" in figure.layout["title"]["text"]


def test_pages_and_api_answers_are_gzipped_for_a_client_that_asks(clinic_world, done_trial) -> None:
    owner = _client(clinic_world["owner"])
    patient = clinic_world["patient_a"]
    for path in (f"/patients/{patient.pk}/", f"/api/v1/patients/{patient.pk}/progress/"):
        plain = owner.get(path)
        packed = owner.get(path, headers={"accept-encoding": "gzip"})
        assert packed["Content-Encoding"] == "gzip" and "Accept-Encoding" in packed["Vary"], path
        assert gzip.decompress(packed.content)[:200] == plain.content[:200], path  # the same answer, compressed


def test_a_figure_with_a_gap_in_its_cloud_is_json_with_nulls() -> None:
    """plotly.js reads JSON: a point that was not triangulated is ``null`` (a gap), never a bare NaN."""
    figure = geometry_figure({"points_m": [[0.1, 0.2, 2.0], [None, None, None], [0.2, 0.3, 2.1]]})
    points = json.loads(to_json(figure))["data"][0]
    assert points["x"] == [0.1, None, 0.2] and points["z"] == [2.0, None, 2.1]


def test_the_trial_page_says_where_the_track_has_no_frames(clinic_world, done_trial) -> None:
    run = done_trial.current_run
    run.result = {**run.result, "quality": {**run.result["quality"], "frame_gaps_s": [[10.0, 11.5]]}}
    run.save(update_fields=["result"])
    page = _client(clinic_world["owner"]).get(f"/trials/{done_trial.pk}/").content.decode()
    assert "No usable frames from 10.0 to 11.5 s" in page


def test_the_trial_page_says_when_left_and_right_were_swapped_back(clinic_world, done_trial) -> None:
    owner, run = _client(clinic_world["owner"]), done_trial.current_run
    assert "Left and right swapped back" not in owner.get(f"/trials/{done_trial.pk}/").content.decode()
    run.result = {**run.result, "quality": {**run.result["quality"], "mirrored_frames": 7}}
    run.save(update_fields=["result"])
    assert (
        "7 frames of a view where the pose detector labelled the body mirror-wise"
        in owner.get(f"/trials/{done_trial.pk}/").content.decode()
    )

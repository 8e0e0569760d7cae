"""In a real browser (Debian's Chromium driven by Playwright): log in, upload, see the status and the charts.

Screenshots are kept under ``test-artifacts/``. `make test` installs Chromium with apt when it is missing;
no browser is downloaded by Playwright itself.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from aclpress_web.celery import app as celery_app
from tests.conftest import zip_folder

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
pytestmark = pytest.mark.django_db(transaction=True)


@pytest.fixture()
def browser_page(live_server):
    if not CHROMIUM.exists():
        pytest.fail("Chromium is missing: apt-get install chromium (make test does it)")
    os.environ["DJANGO_ALLOW_ASYNC_UNSAFE"] = "true"  # Playwright's sync API runs an event loop in this thread
    celery_app.conf.task_always_eager = True  # the live server processes the upload in the request
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM),
            args=[
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--no-first-run",
                "--disable-sync",
            ],
        )
        page = browser.new_page(viewport={"width": 1200, "height": 1000})
        yield page
        browser.close()
    celery_app.conf.task_always_eager = False


def _log_in(page, live_server, username: str, password: str) -> None:
    page.goto(f"{live_server.url}/accounts/login/")
    page.fill("#id_username", username)
    page.fill("#id_password", password)
    page.click("button[type=submit]")
    page.wait_for_url(f"{live_server.url}/")


def test_a_therapist_uploads_a_trial_and_sees_its_charts(
    browser_page, live_server, clinic_world, trial_bundle, tmp_path
) -> None:
    page = browser_page
    _log_in(page, live_server, "owner", "owner-pass-1")
    page.click("text=Upload")
    page.select_option("#id_patient", label="P01")
    page.fill("#id_date", "2026-01-05")
    page.set_input_files("#id_files", str(zip_folder(trial_bundle, tmp_path / "trial.zip")))  # the drop zone's input
    page.click("#drop-send")
    page.wait_for_selector("#status.done")
    for chart in ("chart-displacement", "chart-force"):
        page.wait_for_selector(f"#{chart} .main-svg")
        assert page.locator(f"#{chart} .scatterlayer .trace").count() == 2  # estimated and measured
    page.screenshot(path=str(ARTIFACTS / "trial.png"), full_page=True)
    # A trial page with its results loads within 1.5 s: the 3-D cloud waits until it is asked for.
    page.reload()
    loaded = page.evaluate("performance.getEntriesByType('navigation')[0].loadEventEnd")
    assert loaded < 1500, f"the trial page took {loaded:.0f} ms to load"
    assert page.locator("#chart-geometry .main-svg").count() == 0
    page.click("#show-geometry")
    page.wait_for_selector("#chart-geometry .main-svg", timeout=20_000)
    page.click(f"text={clinic_world['patient_a'].code}")
    page.wait_for_selector("#chart-reps .main-svg")
    assert page.locator("#chart-symmetry .main-svg").count() >= 1  # plotly draws several layers
    page.screenshot(path=str(ARTIFACTS / "patient.png"), full_page=True)
    page.click("text=Cohort")
    page.wait_for_selector("#chart-reps .main-svg")
    page.screenshot(path=str(ARTIFACTS / "cohort.png"), full_page=True)


def test_the_drop_zone_takes_files_dragged_onto_it(browser_page, live_server, clinic_world, trial_bundle) -> None:
    """Files dropped (a DataTransfer, as a file manager's drag gives) are listed and sent with their upload progress."""
    page = browser_page
    _log_in(page, live_server, "owner", "owner-pass-1")
    page.goto(f"{live_server.url}/upload/")
    page.select_option("#id_patient", label="P01")
    page.fill("#id_date", "2026-01-12")
    names = ("trial.json", "calibration.conf", "keypoints.csv", "encoder.csv", "force_plate.csv")
    contents = {name: (trial_bundle / name).read_text() for name in names}
    page.evaluate(
        """files => { const transfer = new DataTransfer();
            for (const [name, text] of Object.entries(files)) transfer.items.add(new File([text], name));
            document.getElementById("drop-zone").dispatchEvent(new DragEvent("drop", {dataTransfer: transfer})); }""",
        contents,
    )
    assert page.locator("#drop-list li").count() == len(names)
    page.click("#drop-send")
    page.wait_for_selector("#status.done")
    assert "week 2" in page.inner_text("h1")  # the session made from the date: 12 Jan is week 1's week on


def test_another_clinics_patient_is_unreachable_in_the_browser(browser_page, live_server, clinic_world) -> None:
    page = browser_page
    _log_in(page, live_server, "outsider", "outsider-pass-1")
    assert page.locator("text=P01").count() == 0
    response = page.goto(f"{live_server.url}/patients/{clinic_world['patient_a'].pk}/")
    assert response.status == 404


def test_the_api_docs_render_with_the_network_cut(browser_page, live_server, clinic_world) -> None:
    """Regression: Swagger UI came from a CDN at @latest, a blank page on a hospital's air-gapped network.

    Every request that is not to the live server is aborted, as a network without internet would.
    """
    page = browser_page
    local = live_server.url
    refused: list[str] = []

    def only_local(route) -> None:
        if route.request.url.startswith(local):
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort()

    page.route("**/*", only_local)
    _log_in(page, live_server, "owner", "owner-pass-1")
    page.goto(f"{local}/api/docs/")
    page.wait_for_selector(".swagger-ui .info .title", timeout=20_000)
    assert "AclPress API" in page.inner_text(".swagger-ui .info .title")
    page.screenshot(path=str(ARTIFACTS / "api-docs.png"))
    page.goto(f"{local}/api/redoc/")
    page.wait_for_selector("text=AclPress API", timeout=20_000)
    page.screenshot(path=str(ARTIFACTS / "api-redoc.png"))
    # ReDoc's own bundle shows Redocly's logo from its CDN, an image: without it the page reads the same.
    assert [url for url in refused if url != "https://cdn.redoc.ly/redoc/logo-mini.svg"] == [], refused

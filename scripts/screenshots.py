"""``make screenshots``: the patient page, a trial page and the PDF report's first page of the processed demo.

Run by ``make screenshots`` after ``DEMO_SERVE=0 scripts/demo.sh`` has loaded and processed the
demo into ``ACLPRESS_VAR_DIR``. It serves that demo on a spare port, logs in as the demo user in
Debian's Chromium (Playwright, no browser download) and writes ``docs/images/patient.png``,
``trial.png`` and ``report.png`` (the report's first page, drawn by PDFium).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pypdfium2
from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parent.parent
IMAGES = ROOT / "docs" / "images"
LOGIN = ("demo", "demo-leg-press")


def _port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _serve(port: int) -> subprocess.Popen:
    server = subprocess.Popen(
        [sys.executable, "manage.py", "runserver", f"127.0.0.1:{port}", "--noreload"],
        cwd=ROOT,
        env=os.environ | {"DEBUG": "1"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    for _ in range(120):
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=2)
            return server
        except OSError:
            time.sleep(0.5)
    server.kill()
    raise SystemExit("the demo server did not start")


def _shoot(base: str) -> None:
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path="/usr/bin/chromium", args=["--no-sandbox", "--disable-gpu"]
        )
        page = browser.new_page(viewport={"width": 1280, "height": 1000})
        page.goto(f"{base}/accounts/login/")
        page.fill("#id_username", LOGIN[0])
        page.fill("#id_password", LOGIN[1])
        page.click("button[type=submit]")
        page.wait_for_url(f"{base}/")
        page.click("text=P01")
        page.wait_for_selector("#chart-lsi-force .main-svg")
        page.screenshot(path=str(IMAGES / "patient.png"), full_page=True)
        href = page.locator("a:has-text('PDF report')").get_attribute("href")
        report = page.request.get(base + href).body()
        page.locator("table a[href^='/trials/']").last.click()
        page.wait_for_selector("#chart-force .main-svg")
        page.screenshot(path=str(IMAGES / "trial.png"), full_page=True)
        browser.close()
    pdf = pypdfium2.PdfDocument(report)
    pdf[0].render(scale=1.6).to_pil().save(IMAGES / "report.png")


def main() -> None:
    IMAGES.mkdir(parents=True, exist_ok=True)
    port = _port()
    server = _serve(port)
    try:
        _shoot(f"http://127.0.0.1:{port}")
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(f"wrote {', '.join(sorted(p.name for p in IMAGES.glob('*.png')))} in {IMAGES.relative_to(ROOT)}")


if __name__ == "__main__":
    main()

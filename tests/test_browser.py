"""The smoke report opened in headless Chromium: every figure loads, every contents link resolves, the
console stays clean. Needs Debian's chromium and chromium-driver (.ci/run installs them)."""

import shutil
from urllib.parse import unquote

import pytest


def _driver():
    from selenium import webdriver

    chromium, chromedriver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (chromium and chromedriver):
        pytest.skip("needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,2000"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=chromedriver))


def test_report_in_a_real_browser(smoke_reference):
    root, _, _ = smoke_reference
    report = root / "reports" / "smoke" / "report.html"
    driver = _driver()
    try:
        driver.get(report.as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.src.slice(0, 22)])")
        assert len(images) >= 10
        assert all(done and width > 0 for done, width, _ in images), images
        hrefs = driver.execute_script(
            "return Array.from(document.querySelectorAll('ul.hr-toc a')).map(a => a.getAttribute('href'))")
        assert len(hrefs) >= 10
        for href in hrefs:  # as a browser resolves a fragment: the id as written, else percent-decoded
            frag = href[1:]
            assert driver.execute_script("return (document.getElementById(arguments[0]) || "
                                         "document.getElementById(arguments[1])) !== null", frag, unquote(frag)), href
        errors = [entry for entry in driver.get_log("browser") if entry["level"] == "SEVERE"]
        assert not errors, errors
        shot = report.with_name("report-browser-test.png")
        driver.save_screenshot(str(shot))
        assert shot.stat().st_size > 10_000
        print(f"screenshot: {shot}")
    finally:
        driver.quit()

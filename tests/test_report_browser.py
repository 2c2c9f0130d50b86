"""The report page in a real browser: Debian's headless Chromium, driven by selenium through chromedriver.

One small --quick report (two grids) is built once for the module; every check reads that page as a
reader would: nothing fetched, no console error, the verdict and every grid's matrix on the first
1400 x 900 px, every figure drawn, a point's settings on hover, its row on a click, sorting, the filter.
A missing browser FAILS (apt-get install chromium chromium-driver; .ci/run installs them).
"""
import json
import shutil
import struct
from pathlib import Path

import pytest

from twist_fmi.cli import main
from twist_fmi.studies import report_words as words
from twist_fmi.studies import screenshot

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "examples" / "paper.toml").as_posix()
W, H = screenshot.WIDTH, screenshot.HEIGHT


@pytest.fixture(scope="module")
def report(tmp_path_factory, fmu_dir):
    """Two grids: the sampling grid (both orderings, 2 file and 2 boundary starts) and one with a delay axis."""
    d = tmp_path_factory.mktemp("browser")
    f = d / "r.toml"
    f.write_text(f'title = "browser"\n[[grid]]\nname = "sampling"\nexperiment = "{PAPER}"\nh = [2e-3, 5e-3, 1e-2]\n'
                 'starts = {file = true, boundary = 2}\n'
                 f'[[grid]]\nname = "delay"\nexperiment = "{PAPER}"\nh = [1e-3, 2e-3]\norderings = ["gauss-seidel"]\n'
                 'delay_samples = [0, 1]\n')
    out = d / "out"
    assert main(["report", str(f), "--out", str(out), "--quick", "--jobs", "2", "--no-progress",
                 "--fmu-dir", str(fmu_dir)]) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def browser(report):
    exe, drv = shutil.which("chromium"), shutil.which("chromedriver")
    if not exe or not drv:
        pytest.fail(f"the browser test needs Debian's chromium and chromium-driver ({screenshot.INSTALL}); found "
                    f"chromium: {exe}, chromedriver: {drv}")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = exe
    for flag in screenshot.FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--window-size={W},{H}")
    opts.add_argument(f"--user-data-dir={report[0].parent / 'profile'}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    d = webdriver.Chrome(options=opts, service=Service(executable_path=drv))
    try:
        d.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                          {"width": W, "height": H, "deviceScaleFactor": 1, "mobile": False})
        d.get((report[0] / "index.html").as_uri())
        yield d
    finally:
        d.quit()


def _requests(d) -> list:
    out = []
    for e in d.get_log("performance"):
        m = json.loads(e["message"])["message"]
        if m["method"] == "Network.requestWillBeSent":
            out.append(m["params"]["request"]["url"])
    return out


def test_the_page_loads_with_no_console_error_and_fetches_nothing(browser, report):
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert errors == []
    urls = _requests(browser)
    page = (report[0] / "index.html").as_uri()
    # the page itself, its inline data: and the browser's own chrome:// new-tab page before it: no network
    assert page in urls and all(u.split(":", 1)[0] in ("file", "data", "chrome") for u in urls), urls
    assert [u for u in urls if u.startswith("file:")] == [page]


def test_the_verdict_and_every_grids_matrix_are_on_the_first_screen(browser, report):
    s = report[1]
    view = browser.execute_script("return [window.innerWidth, window.innerHeight, window.scrollY]")
    assert view == [W, H, 0]
    rect = "var r = arguments[0].getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom];"
    v = browser.find_element("id", "verdict")
    left, top, right, bottom = browser.execute_script(rect, v)
    assert 0 <= top and bottom <= H and right <= W
    assert "Gauss-Seidel" in v.text and "Jacobi" in v.text and "certified h*" in v.text
    cards = browser.find_elements("css selector", ".matrix-card")
    assert [c.get_attribute("data-grid") for c in cards] == ["sampling", "delay"]
    for c in cards:
        left, top, right, bottom = browser.execute_script(rect, c)
        assert 0 <= left and right <= W and 0 <= top and bottom <= H, (c.get_attribute("data-grid"), bottom)
        loops = [lp for lp in s["loops"] if lp["grid"] == c.get_attribute("data-grid")]
        body = c.find_elements("css selector", "table.matrix tbody tr")
        assert len(body) == len(loops)
        assert "Every start" in c.text
    # a cell says what the points say: the sampling grid's Jacobi row at the largest h
    rows = [r for r in s["rows"] if r["grid"] == "sampling" and r["ordering"] == "jacobi" and r["h"] == 1e-2]
    cell = cards[0].find_elements("css selector", "tbody tr")[1].find_elements("css selector", "td.c")[-1]
    want = "pass" if all(r["passed"] for r in rows) else "fail"
    assert want in cell.get_attribute("class").split()
    assert f"{sum(r['passed'] for r in rows)} of {len(rows)} starts pass" in cell.get_attribute("data-tip")
    # every start in words, with its state: 2 from the file, 2 on V = R
    assert "4 starts per loop: the experiment's 2 initial states (x1 = 0 rad, x2 = 1.6 rad/s;" in cards[0].text
    assert "2 on V = R, the boundary of G_R" in cards[0].text


def test_every_figure_is_drawn(browser):
    imgs = browser.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight])")
    assert len(imgs) >= 5 and all(ok and w > 0 and h > 0 for _, ok, w, h in imgs), imgs
    svgs = browser.execute_script("return Array.from(document.querySelectorAll('svg.fig')).map(s => "
                                  "[s.dataset.figure, s.getBoundingClientRect().width, s.getBoundingClientRect().height])")
    assert [n for n, _, _ in svgs] == ["band", "settling", "maxV"] and all(w > 100 and h > 100 for _, w, h in svgs)


def test_hover_shows_a_points_settings_and_a_click_opens_its_row(browser, report):
    from selenium.webdriver.common.action_chains import ActionChains
    by_key = {r["key"]: r for r in report[1]["rows"]}
    pts = browser.find_elements("css selector", "svg.fig[data-figure=band] g.pt")
    assert len(pts) == 2 * sum(1 for r in by_key.values() if r["grid"] == "sampling" and r.get("band_x1"))
    g = pts[-1]
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", g)
    ActionChains(browser).move_to_element(g).perform()
    tip = browser.find_element("id", "tip")
    assert tip.is_displayed()
    r = by_key[g.get_attribute("data-key")]
    assert tip.text.startswith(f"{words.ordering(r['ordering'])} master, h = {words.step(r['h'])}")
    assert f"start: {words.start(r['start'], r['x0'])}" in tip.text
    assert f"result: {words.outcome(r).upper()}" in tip.text
    # a matrix cell too
    cell = browser.find_element("css selector", ".matrix-card td.c")
    browser.execute_script("window.scrollTo(0, 0)")
    ActionChains(browser).move_to_element(cell).perform()
    assert tip.is_displayed() and "starts pass" in tip.text
    # the click: the point's row, selected and in view, with its replay command open where it has one
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", g)
    ActionChains(browser).move_to_element(g).click().perform()
    row = browser.find_element("id", f"row-{r['key']}")
    assert "sel" in row.get_attribute("class").split() and row.is_displayed()
    top, bottom = browser.execute_script("var b = arguments[0].getBoundingClientRect(); return [b.top, b.bottom]", row)
    assert 0 <= top and bottom <= H
    if r.get("replay"):
        assert row.find_element("css selector", "details").get_attribute("open") is not None
        assert row.find_element("css selector", "details code").get_attribute("textContent") == r["replay"]


def _column(browser, name) -> list:
    ths = browser.find_elements("css selector", "#points-table thead th")
    i = [th.text.split(" [")[0] for th in ths].index(name)
    return i, browser.execute_script(
        "return Array.from(document.querySelectorAll('#points-table tbody tr')).filter(r => r.style.display !== 'none')"
        ".map(r => r.cells[arguments[0]].getAttribute('data-v'))", i)


def test_the_point_table_sorts_and_filters(browser, report):
    s = report[1]
    ths = browser.find_elements("css selector", "#points-table thead th")
    heads = [th.text for th in ths]
    assert "h [s]" in heads and "band_x1 [rad]" in heads and "settling_time [s]" in heads and "replay" in heads
    i, _ = _column(browser, "band_x1")
    browser.execute_script("arguments[0].scrollIntoView()", ths[i])
    ths[i].click()
    _, v = _column(browser, "band_x1")
    nums = [float(x) for x in v if x is not None]
    assert len(nums) == sum(1 for r in s["rows"] if r.get("band_x1") is not None) and nums == sorted(nums)
    assert all(x is None for x in v[len(nums):])        # no value: last
    ths[i].click()
    _, v = _column(browser, "band_x1")
    assert [float(x) for x in v if x is not None] == sorted(nums, reverse=True)
    box = browser.find_element("id", "filter")
    box.send_keys("jacobi")
    shown = browser.execute_script("return Array.from(document.querySelectorAll('#points-table tbody tr'))"
                                   ".filter(r => r.style.display !== 'none').map(r => r.id.slice(4))")
    assert sorted(shown) == sorted(r["key"] for r in s["rows"] if r["ordering"] == "jacobi")
    box.clear()
    box.send_keys(" ")   # an input event: the filter cleared
    assert len(browser.find_elements("css selector", "#points-table tbody tr")) == len(s["rows"])


def test_a_screenshot_of_the_first_screen(report, tmp_path):
    png = screenshot.screenshot(report[0] / "index.html", tmp_path / "first-screen.png")
    head = png.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", head[16:24]) == (W, H)


def test_every_rows_replay_the_failures_logs_and_the_provenance_are_on_the_page(report):
    import html
    out, s = report
    page = (out / "index.html").read_text()
    text = html.unescape(page)
    assert page.count("<details><summary>replay</summary>") == len(s["rows"])
    for r in s["rows"]:
        assert f"<code>{r['replay']}</code>" in text and r["replay"].startswith("twist-fmi cosim ")
        if r["log"] is not None:   # the failures keep their MCAP log (--keep-logs failed), linked beside the file
            assert f'<a href="{r["log"]}">log</a>' in page and (out / r["log"]).is_file()
    assert any(r["log"] for r in s["rows"]) and all(r["log"] for r in s["rows"] if not r["passed"])
    p = s["provenance"]
    assert p["date"] in text and p["host"] in text and p["command"] in text
    assert (p["git_commit"] is None) or p["git_commit"] in text
    assert html.escape(p["report_file"]["text"], quote=False).strip() in page.replace("&#34;", '"').replace("&#39;", "'")
    for f in p["fmus"]:
        assert len(f["sha256"]) == 64 and f["sha256"] in page


def test_a_refined_bracket_is_rendered_in_s_and_hz(report):
    """The sweep's refined bracket (--refine, refine.py's entry) in the matrix and the verdict, not italic."""
    import copy
    import html

    from twist_fmi.studies import report_file, report_html, report_page
    out, s0 = report
    s = copy.deepcopy(s0)
    lp = next(lp for lp in s["loops"] if lp["grid"] == "sampling" and lp["ordering"] == "gauss-seidel")
    lp["refined"] = {"passes_at": 1.23e-3, "fails_at": 1.28e-3, "passes_at_hz": 1 / 1.23e-3,
                     "fails_at_hz": 1 / 1.28e-3, "rel_width": 0.0407, "points": 5, "stopped": None}
    spec = report_file.quick(report_file.load(s["source"]))
    page = report_html.render(spec, s, {}, report_page.COLUMNS, report_page._base(spec, "sampling"))
    text = html.unescape(page)
    assert '<td class="num " data-tip="passes at h = 1.23 ms (813 Hz); fails at h = 1.28 ms (781 Hz) (refined by ' \
           'bisection over 5 more h to 4.1 %)' in text
    assert "1.23 ms <small>813 Hz</small>" in page and "1.28 ms <small>781 Hz</small>" in page
    assert "passes at h = 1.23 ms (813 Hz), fails at h = 1.28 ms (781 Hz)" in text and "refined to 4.1 %" in text
    # without it, the grid's own values, in italics
    assert 'class="num  grid"' in (out / "index.html").read_text()

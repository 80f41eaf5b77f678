"""report.html: self-contained, and rendered without errors in headless Chromium (Debian's
``chromium`` package, which ``make test`` installs) with every policy in the table and animated."""

from __future__ import annotations

import base64
import json
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from nao_reach_compare.cli import main
from nao_reach_compare.html_report import REPORT_HTML, animation
from nao_reach_compare.report import PLOT_FILES

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
POLICIES = ["line", "random"]
N_EPISODES = 2


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny real comparison: the two reference policies on 2 scenarios."""
    out = tmp_path_factory.mktemp("report") / "out"
    assert main(["--episodes", str(N_EPISODES), "--policies", *POLICIES, "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def browser() -> Any:
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium package (`make test` does: "
                    "apt-get update && apt-get install -y chromium)", pytrace=False)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the Python package playwright is missing: pip install -e '.[dev]'", pytrace=False)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def _load(browser: Any, page_path: Path, wait_ms: int = 600) -> dict[str, Any]:
    """Open ``page_path`` and return what went wrong (console errors, page errors, failed requests,
    requests to anything but the page itself or a data URI) and the open page."""
    page = browser.new_page(viewport={"width": 1300, "height": 900})
    url = page_path.resolve().as_uri()
    seen: dict[str, list[str]] = {"console_errors": [], "page_errors": [], "failed": [], "external": []}
    page.on("console", lambda m: seen["console_errors"].append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: seen["page_errors"].append(str(e)))
    page.on("requestfailed", lambda r: seen["failed"].append(f"{r.url}: {r.failure}"))
    page.on("request", lambda r: None if r.url == url or r.url.startswith("data:")
            else seen["external"].append(r.url))
    page.goto(url, wait_until="load")
    page.wait_for_timeout(wait_ms)
    return {"page": page, **seen}


def _problems(loaded: dict[str, Any]) -> dict[str, list[str]]:
    return {k: v for k, v in loaded.items() if k != "page" and v}


def test_page_is_self_contained(report_dir: Path) -> None:
    text = (report_dir / REPORT_HTML).read_text()
    assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", text, re.I), "an external URL in the page"
    sources = re.findall(r'src="([^"]*)"', text)
    assert len(sources) == len(PLOT_FILES)
    prefix = "data:image/png;base64,"
    inlined = {base64.b64decode(s[len(prefix):]) for s in sources if s.startswith(prefix)}
    assert inlined == {(report_dir / name).read_bytes() for name in PLOT_FILES.values()}
    assert "<link" not in text and "@import" not in text


def test_page_renders_without_errors_and_shows_every_policy(report_dir: Path, browser: Any) -> None:
    loaded = _load(browser, report_dir / REPORT_HTML)
    page = loaded["page"]
    try:
        assert _problems(loaded) == {}
        names = page.locator("#results tbody tr td:first-child").all_inner_texts()
        assert names == POLICIES
        for name in POLICIES:
            assert page.get_by_text(name, exact=True).first.is_visible()
            canvas = page.locator(f'canvas[data-policy="{name}"]')
            assert canvas.count() == 1 and canvas.is_visible()
            # Something is drawn: pixels that are not transparent.
            painted = canvas.evaluate(
                "c => { const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
                " let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 0; return n; }")
            assert painted > 1000, (name, painted)
        assert page.locator("canvas[data-policy]").count() == len(POLICIES)
        # The plots decoded, and the animation advances on its own.
        widths = page.locator(".plots img").evaluate_all("imgs => imgs.map(i => i.naturalWidth)")
        assert len(widths) == len(PLOT_FILES) and min(widths) > 0
        first = int(page.locator('canvas[data-policy="random"]').get_attribute("data-frame"))
        page.wait_for_timeout(300)
        later = int(page.locator('canvas[data-policy="random"]').get_attribute("data-frame"))
        assert later > first
        # The slider shows a chosen step: each canvas clamps it to its own episode.
        page.locator("#step").fill("3")
        frames = {n: int(page.locator(f'canvas[data-policy="{n}"]').get_attribute("data-frame"))
                  for n in POLICIES}
        assert frames == {n: 3 for n in POLICIES}
        assert _problems(loaded) == {}
    finally:
        page.close()


def test_the_check_sees_a_broken_page(tmp_path: Path, browser: Any) -> None:
    """The browser check can fail: a script error, a console error and a failed request are seen."""
    broken = tmp_path / "broken.html"
    broken.write_text("<!DOCTYPE html><html><body><img src='http://127.0.0.1:9/missing.png'>"
                      "<script>console.error('boom'); undefinedFunction();</script></body></html>")
    loaded = _load(browser, broken, wait_ms=300)
    loaded["page"].close()
    problems = _problems(loaded)
    assert any("boom" in e for e in problems["console_errors"])
    assert any("undefinedFunction" in e for e in problems["page_errors"])
    assert problems["failed"] and problems["external"] == ["http://127.0.0.1:9/missing.png"]


def test_animation_is_drawn_from_the_recorded_joint_angles(report_dir: Path) -> None:
    """The arm drawn at each step is the kinematics of the recorded joint angles: its last capsule
    ends at the hand position the env observed (to the page's millimetre)."""
    results = json.loads((report_dir / "results.json").read_text())
    shown = [r for r in results["episodes"] if r["seed"] == results["showcase_seed"]]
    assert sorted(r["policy"] for r in shown) == sorted(POLICIES)
    for r in shown:
        assert len(r["joint_rad"]) == r["steps"] + 1 and len(r["joint_rad"][0]) == 4
        a = animation(r)
        hand_mm = np.array([step[-1][1] for step in a["arm"]])
        assert np.abs(hand_mm - np.asarray(r["hand_positions_m"]) * 1e3).max() <= 0.5 + 1e-9
        assert len(a["boxes"]) == 1 and len(a["boxes"][0]) >= 1  # a static box, drawn once
    others = [r for r in results["episodes"] if r["seed"] != results["showcase_seed"]]
    assert others and all("joint_rad" not in r for r in others)


def test_report_only_rebuilds_the_page_elsewhere(report_dir: Path, tmp_path: Path, browser: Any) -> None:
    out = tmp_path / "rebuilt"
    assert main(["--report-only", str(report_dir), "--out", str(out), "--quiet"]) == 0
    assert (out / REPORT_HTML).read_text() == (report_dir / REPORT_HTML).read_text()
    # The page stands alone: moved away from its directory, it still loads whole.
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(out / REPORT_HTML, alone / "page.html")
    loaded = _load(browser, alone / "page.html", wait_ms=300)
    loaded["page"].close()
    assert _problems(loaded) == {}

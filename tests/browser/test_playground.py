"""The playground and the docs pages in a real browser (Debian's Chromium through Playwright).

The playground's answers are checked against the API: the same request sent to ``POST /v1/plan``
must give the same length as the row the page shows.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.settings import Settings
from tests.browser.conftest import CHROMIUM, ENABLE, Watch
from tests.service.conftest import LiveServer

if CHROMIUM is None:
    pytest.skip(ENABLE, allow_module_level=True)
pytest.importorskip("playwright", reason="pip install -e '.[dev]' (playwright)")
from playwright.sync_api import TimeoutError as playwright_timeout  # noqa: E402

EXAMPLES = json.loads(
    (Path(__file__).resolve().parents[2] / "service/static/examples.json").read_text()
)["examples"]
TIMEOUT_MS = 60_000
Page = tuple[Any, Watch]


def example(example_id: str) -> dict[str, Any]:
    (found,) = [e for e in EXAMPLES if e["id"] == example_id]
    return found


def open_playground(page: Any, server: str) -> None:
    page.goto(f"{server}/")
    page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)


def coloured_pixels(page: Any, testid: str, algorithm: str) -> int:
    """Pixels of ``algorithm``'s colour (as the page assigns it) on a canvas."""
    script = """([testid, algorithm]) => {
        const canvas = document.querySelector(`[data-testid="${testid}"]`);
        const swatch = document.querySelector(
            `tr[data-algorithm="${algorithm}"] .swatch`);
        const rgb = getComputedStyle(swatch).backgroundColor.match(/\\d+/g).map(Number);
        const data = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
        let n = 0;
        for (let i = 0; i < data.length; i += 4) {
            if (Math.abs(data[i] - rgb[0]) < 8 && Math.abs(data[i + 1] - rgb[1]) < 8
                && Math.abs(data[i + 2] - rgb[2]) < 8 && data[i + 3] > 200) n++;
        }
        return n;
    }"""
    return int(page.evaluate(script, [testid, algorithm]))


def test_compare_two_algorithms_on_an_example(page: Page, server: str) -> None:
    tab, watch = page
    open_playground(tab, server)
    chosen = example("aco_textbook_20x20")
    tab.get_by_test_id("example-select").select_option(chosen["id"])
    tab.get_by_test_id("algorithm-select").select_option(["astar", "aco_hybrid"])
    tab.get_by_test_id("run").click()
    rows = tab.get_by_test_id("result-row")
    tab.wait_for_function(
        "document.querySelectorAll('[data-testid=result-row]').length === 2", timeout=TIMEOUT_MS
    )
    shown = {
        rows.nth(i).get_attribute("data-algorithm"): (
            rows.nth(i).get_attribute("data-status"),
            rows.nth(i).get_attribute("data-length"),
        )
        for i in range(rows.count())
    }
    assert set(shown) == {"astar", "aco_hybrid"}
    for algorithm, (status, length) in shown.items():
        assert status == "SOLVED", (algorithm, status)
        request = {
            "map": chosen["map"],
            "start": chosen["start"],
            "goal": chosen["goal"],
            "algorithm": algorithm,
            "seed": 1,
            "time_limit_s": 20,
            "compare_optimal": True,
        }
        answer = httpx.post(f"{server}/v1/plan", json=request, timeout=60).json()
        assert answer["status"] == "SOLVED"
        assert float(length) == answer["length"], algorithm
    # the grid optimum of this map is 37.8995 (tests/data/aco_grids/README.md)
    assert abs(float(shown["astar"][1]) - 37.8995) < 1e-4
    hybrid = tab.locator("[data-testid=result-row][data-algorithm=aco_hybrid]")
    assert int(hybrid.get_attribute("data-progress-events")) >= 1  # SSE progress was read
    plot = tab.get_by_test_id("convergence-plot")
    assert int(plot.get_attribute("data-points")) >= 1  # aco_hybrid's iterations
    assert coloured_pixels(tab, "convergence-plot", "aco_hybrid") > 50
    for algorithm in shown:  # each path drawn in its own colour
        assert coloured_pixels(tab, "map-canvas", algorithm) > 50, algorithm
    row = tab.locator("[data-testid=result-row][data-algorithm=astar]")
    assert "+0.00 %" in row.inner_text()  # gap to the optimum
    watch.assert_clean()


def test_run_options_reach_the_request(page: Page, server: str) -> None:
    """refine, 4-connected moves and the robot radius as the API sees them."""
    tab, watch = page
    open_playground(tab, server)
    chosen = example("aco_textbook_20x20")
    tab.get_by_test_id("example-select").select_option(chosen["id"])
    tab.get_by_test_id("algorithm-select").select_option(["astar", "dijkstra"])
    tab.locator("#refine").check()
    tab.locator("#radius").fill("0.2")
    tab.locator("#connectivity").select_option("4")
    tab.get_by_test_id("run").click()
    tab.wait_for_function(
        "document.querySelectorAll('[data-testid=result-row]').length === 2", timeout=TIMEOUT_MS
    )
    base = {"map": chosen["map"], "start": chosen["start"], "goal": chosen["goal"]}
    for algorithm in ("astar", "dijkstra"):
        row = tab.locator(f"[data-testid=result-row][data-algorithm={algorithm}]")
        request = {**base, "algorithm": algorithm, "refine": True, "robot_radius": 0.2}
        request["connectivity"] = 4
        answer = httpx.post(f"{server}/v1/plan", json=request, timeout=60).json()
        assert answer["status"] == "SOLVED" == row.get_attribute("data-status")
        assert float(row.get_attribute("data-length")) == answer["length"]
        assert answer["length"] < 42.0  # refined below the 4-connected optimum (README: 42)
    watch.assert_clean()


def test_a_problem_is_shown_with_its_detail(page: Page, server: str) -> None:
    tab, watch = page
    open_playground(tab, server)
    tab.get_by_test_id("example-select").select_option("aco_textbook_20x20")
    tab.get_by_test_id("algorithm-select").select_option(["theta_star"])
    # the start on cell (row 0, col 7), a wall: world (7.5, 19.5)
    canvas = tab.get_by_test_id("map-canvas")
    box = canvas.bounding_box()
    scale = (box["width"] - 16) / 20
    canvas.click(position={"x": 8 + 7.5 * scale, "y": 8 + (20 - 19.5) * scale})
    tab.get_by_test_id("run").click()
    row = tab.locator("[data-testid=result-row][data-algorithm=theta_star]")
    row.wait_for(timeout=TIMEOUT_MS)
    assert row.get_attribute("data-status") == "START_OCCUPIED"
    job = httpx.get(f"{server}/v1/jobs/{row.get_attribute('data-job')}", timeout=10).json()
    assert job["error"]["code"] == "START_OCCUPIED"
    assert job["error"]["detail"] in row.inner_text()  # the problem's detail, as the API says
    assert "Start [7.5, 19.5] is inside an obstacle." in row.inner_text()
    watch.assert_clean()


def test_polygon_map_with_the_maklink_graph(page: Page, server: str) -> None:
    tab, watch = page
    open_playground(tab, server)
    tab.get_by_test_id("example-select").select_option("factory_polygons")
    tab.get_by_test_id("algorithm-select").select_option(["aco_maklink", "visibility_graph"])
    tab.locator("#show-graph").check()
    tab.get_by_test_id("run").click()
    tab.wait_for_function(
        "document.querySelectorAll('[data-testid=result-row]').length === 2", timeout=TIMEOUT_MS
    )
    rows = tab.get_by_test_id("result-row")
    lengths = {
        rows.nth(i).get_attribute("data-algorithm"): float(rows.nth(i).get_attribute("data-length"))
        for i in range(2)
    }
    assert lengths["visibility_graph"] <= lengths["aco_maklink"] + 1e-9
    assert abs(lengths["visibility_graph"] - 50.11) < 0.01  # README: the factory's optimum
    watch.assert_clean()


def test_upload_click_and_paint_use_the_service_coordinates(page: Page, server: str) -> None:
    """Rows top first, y up, points at cell centres: a wall painted down column 3 from the top
    row to row 6 must give the same plan as the same rows sent to the API."""
    tab, watch = page
    open_playground(tab, server)
    data = Path(__file__).resolve().parents[1] / "data" / "movingai" / "empty-8-8.map"
    tab.locator("#upload").set_input_files(str(data))
    canvas = tab.get_by_test_id("map-canvas")
    box = canvas.bounding_box()
    scale = (box["width"] - 16) / 8

    def at(x: float, y: float) -> tuple[float, float]:  # world metres -> page pixels
        return box["x"] + 8 + x * scale, box["y"] + 8 + (8 - y) * scale

    tab.locator("button[data-tool=start]").click()
    tab.mouse.click(*at(0.4, 7.6))  # snaps to the centre of cell (0, 0): (0.5, 7.5)
    tab.locator("button[data-tool=goal]").click()
    tab.mouse.click(*at(7.3, 7.2))  # cell (0, 7): (7.5, 7.5)
    tab.locator("button[data-tool=paint]").click()
    tab.mouse.move(*at(3.5, 7.5))
    tab.mouse.down()
    tab.mouse.move(*at(3.5, 1.5), steps=24)  # rows 0..6 of column 3
    tab.mouse.up()
    tab.get_by_test_id("algorithm-select").select_option(["astar"])
    tab.get_by_test_id("run").click()
    row = tab.locator("[data-testid=result-row][data-algorithm=astar]")
    row.wait_for(timeout=TIMEOUT_MS)
    rows = ["...@...." if r < 7 else "........" for r in range(8)]
    request = {
        "map": {"kind": "grid", "resolution": 1.0, "origin": [0, 0], "rows": rows},
        "start": [0.5, 7.5],
        "goal": [7.5, 7.5],
        "algorithm": "astar",
    }
    answer = httpx.post(f"{server}/v1/plan", json=request, timeout=60).json()
    assert row.get_attribute("data-status") == "SOLVED"
    assert float(row.get_attribute("data-length")) == answer["length"]
    assert answer["length"] > 7.0 + 4  # it goes round the wall's open bottom end
    watch.assert_clean()


def test_swagger_try_it_out_runs_an_example(page: Page, server: str) -> None:
    tab, watch = page
    tab.goto(f"{server}/docs#/planning/plan")
    block = tab.locator("#operations-planning-plan")
    block.wait_for(timeout=TIMEOUT_MS)
    # The deep link opens the operation once Swagger has rendered it; clicking its summary
    # while that is under way closed it again (a CI run waited 240 s for the examples). Wait
    # for the deep link first and click only if it did not open the operation.
    opened = tab.locator("#operations-planning-plan.is-open")
    try:
        opened.wait_for(timeout=15_000)
    except playwright_timeout:
        block.locator(".opblock-summary").click()
        opened.wait_for(timeout=TIMEOUT_MS)
    body = block.locator(".opblock-section-request-body")
    # Swagger resolves the whole schema before it draws the examples; on a first run (cold
    # numba caches compiling in the pool beside it) that once took longer than 30 s.
    examples = body.locator(".examples-select select")
    examples.wait_for(timeout=4 * TIMEOUT_MS)
    examples.select_option("polygons_visibility_graph")
    block.locator(".execute").click()
    status = block.locator(".live-responses-table tbody .response-col_status").first
    status.wait_for(timeout=TIMEOUT_MS)
    assert status.inner_text().strip() == "200"
    assert '"SOLVED"' in block.locator(".live-responses-table").inner_text()
    watch.assert_clean()


KEY = "playground-test-key"


@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The app with an API key (issue 12's PLANNER_API_KEYS); skipped where it has none."""
    if "api_keys" not in Settings.model_fields:
        pytest.skip("this service has no API keys (Settings.api_keys)")
    db = tmp_path_factory.mktemp("keyed-store") / "jobs.sqlite3"
    live = LiveServer(Settings(workers=1, db=str(db), api_keys=KEY))
    with live:
        yield f"http://127.0.0.1:{live.port}"


def test_with_api_keys_the_key_field_is_sent(page: Page, keyed_server: str) -> None:
    tab, watch = page
    tab.goto(f"{keyed_server}/")
    tab.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
    assert "401" in tab.locator("#message").inner_text() or "key" in (
        tab.locator("#message").inner_text().lower()
    )
    # the browser logs the refused GET /v1/algorithms; nothing else may fail
    assert all("401" in e for e in watch.errors), watch.errors
    watch.errors.clear()
    tab.locator("#api-key").fill(KEY)
    tab.locator("#api-key").dispatch_event("change")
    tab.locator("#algorithms option[value=astar]").wait_for(state="attached", timeout=TIMEOUT_MS)
    tab.get_by_test_id("algorithm-select").select_option(["astar"])
    tab.get_by_test_id("run").click()
    row = tab.locator("[data-testid=result-row][data-algorithm=astar]")
    row.wait_for(timeout=TIMEOUT_MS)
    assert row.get_attribute("data-status") == "SOLVED"
    job = httpx.get(
        f"{keyed_server}/v1/jobs/{row.get_attribute('data-job')}",
        headers={"Authorization": f"Bearer {KEY}"},
        timeout=10,
    )
    assert job.status_code == 200 and job.json()["state"] == "succeeded"
    assert httpx.get(f"{keyed_server}/v1/jobs", timeout=10).status_code == 401
    row.get_by_role("button", name="copy as curl").click()
    curl = tab.locator("#curl").inner_text()
    assert "$PLANNER_API_KEY" in curl and KEY not in curl
    watch.assert_clean()


@pytest.mark.parametrize(
    ("path", "ready", "texts"),
    [
        ("/docs", ".opblock", ["createJob", "listAlgorithms", "jobEvents", "Plan a path now"]),
        ("/redoc", "[role=menuitem], .menu-content", ["Plan a path now", "Submit a planning job"]),
    ],
)
def test_docs_render_offline(
    page: Page, server: str, path: str, ready: str, texts: list[str]
) -> None:
    tab, watch = page
    tab.goto(f"{server}{path}")
    tab.wait_for_selector(ready, timeout=TIMEOUT_MS)
    for text in texts:
        tab.get_by_text(text).filter(visible=True).first.wait_for(timeout=TIMEOUT_MS)
    watch.assert_clean()

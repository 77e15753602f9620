"""The playground's files as the app serves them (the page itself runs in tests/browser).

The built-in examples must be what ``scripts/playground_examples.py`` makes from ``tests/data``
and each must be a solvable plan request; the page must name no outside host and carry the
stable test hooks.
"""

from __future__ import annotations

import importlib.util
import json
import re
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from service.settings import Settings
from tests.service.conftest import LiveServer

ROOT = Path(__file__).resolve().parents[2]
STATIC = ROOT / "service" / "static"
HOOKS = ("map-canvas", "example-select", "algorithm-select", "run", "convergence-plot")


@pytest.fixture(scope="module")
def roomy(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """The app with the default limits (the Moving AI warehouse example has 10,143 cells)."""
    db = tmp_path_factory.mktemp("store") / "jobs.sqlite3"
    with LiveServer(Settings(workers=1, db=str(db))) as client:
        yield client


def test_examples_file_is_built_from_the_test_data() -> None:
    spec = importlib.util.spec_from_file_location(
        "examples", ROOT / "scripts/playground_examples.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert (STATIC / "examples.json").read_text() == module.render(), (
        "service/static/examples.json is stale: run python scripts/playground_examples.py"
    )
    ids = [e["id"] for e in json.loads(module.render())["examples"]]
    assert {"aco_textbook_20x20", "aco_variant_20x20_winsleo", "warehouse_polygons"} <= set(ids)
    assert any(e.startswith("room-") or e.startswith("warehouse-") for e in ids)  # Moving AI


def test_every_example_is_a_solvable_request(roomy: httpx.Client) -> None:
    examples = roomy.get("/static/examples.json").json()["examples"]
    for example in examples:
        kind = example["map"]["kind"]
        body = {
            "map": example["map"],
            "start": example["start"],
            "goal": example["goal"],
            "algorithm": "astar" if kind == "grid" else "visibility_graph",
        }
        answer = roomy.post("/v1/plan", json=body)
        assert answer.status_code == 200, (example["id"], answer.text)
        assert answer.json()["status"] == "SOLVED"
        if example["id"] == "aco_textbook_20x20":  # tests/data/aco_grids/README.md
            assert abs(answer.json()["length"] - 37.8995) < 1e-4
        optimum = re.search(r"optimum ([\d.]+)", example["source"])
        if optimum:  # a Moving AI scenario line: A* equals its optimum
            assert abs(answer.json()["length"] - float(optimum.group(1))) < 1e-3


def test_the_page_and_its_files_are_served(roomy: httpx.Client) -> None:
    page = roomy.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    html = page.text
    for hook in HOOKS:
        assert f'data-testid="{hook}"' in html, hook
    assets = re.findall(r"""(?:src|href)=["'](/static/[^"']+)["']""", html)
    assert {"/static/playground.js", "/static/playground.css"} <= set(assets)
    for asset in assets:
        served = roomy.get(asset)
        assert served.status_code == 200, asset
        assert served.content == (STATIC / asset.removeprefix("/static/")).read_bytes()
    assert (
        roomy.get("/static/playground.js")
        .headers["content-type"]
        .startswith(("text/javascript", "application/javascript"))
    )
    assert roomy.get("/static/nope.js").status_code == 404
    alias = roomy.get("/ui", follow_redirects=False)
    assert alias.status_code == 308 and alias.headers["location"] == "/"


def test_the_page_names_no_outside_host() -> None:
    for name in ("index.html", "playground.js", "playground.css"):
        text = (STATIC / name).read_text()
        assert not re.search(r"https?://", text), name
    script = (STATIC / "playground.js").read_text()
    assert "EventSource" not in script.replace("EventSource cannot", "")  # fetch-based SSE
    for hook in ("result-row", "data-algorithm", "data-status", "data-length"):
        assert hook in script


def test_a_failed_job_names_the_point_as_the_plan_endpoint_does(roomy: httpx.Client) -> None:
    """The playground shows a job's problem detail: it must say what POST /v1/plan says."""
    body = {
        "map": {"kind": "grid", "rows": ["....#", ".##.#", "....."]},
        "start": [1.5, 1.5],
        "goal": [4.5, 0.5],
        "algorithm": "astar",
        "robot_radius": 0.1,
    }
    sync = roomy.post("/v1/plan", json=body).json()
    assert sync["code"] == "START_OCCUPIED"
    job = roomy.post("/v1/jobs", json=body).json()
    with roomy.stream("GET", f"/v1/jobs/{job['id']}/events") as events:
        for _ in events.iter_lines():
            pass
    error = roomy.get(f"/v1/jobs/{job['id']}").json()["error"]
    assert error["code"] == "START_OCCUPIED"
    assert (
        error["detail"]
        == sync["detail"]
        == ("Start [1.5, 1.5] is inside an obstacle (robot radius 0.1 m).")
    )

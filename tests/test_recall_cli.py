"""onboard recall fit / evaluate and bench recall, end to end on a small dataset (the
command line in process)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from onboard.protocol import ProtocolConfig
from onboard.recall.model import load_model
from sim_hw.dataset import generate

SMALL = ProtocolConfig(down_faces=(0,), out_faces=(0, 2), offsets=(0.0,))


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("recall")
    prim, comp = root / "primitive", root / "complex"
    generate("primitive", prim, n_objects=12, config=SMALL, csv=False, mcap=False, progress=False)
    generate("complex", comp, n_objects=6, config=SMALL, csv=False, mcap=False, progress=False)
    return prim, comp


@pytest.mark.slow
def test_fit_writes_a_model_that_loads_and_recalls_its_own_objects(cli, datasets, tmp_path):
    prim, comp = datasets
    out = tmp_path / "model"
    data = ["--data", str(prim), "--data", str(comp)]
    r = cli("onboard", "recall", "fit", *data, "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    card = json.loads(r.stdout)
    assert card["n_objects"] == 18
    assert card["E_normalised"] >= 1.0
    model = load_model(out)
    assert len(model.object_ids) == 18
    for i in (0, 5, 17):
        assert model.recall(model.rrvs[i], k=1)[0].object_id == model.object_ids[i]
    text = (out / "README.md").read_text()
    assert model.meta["dataset_fingerprint"] in text
    assert f"d = {model.n_components}" in text


def test_fit_on_a_folder_without_dataset_names_it(cli, tmp_path):
    r = cli("onboard", "recall", "fit", "--data", str(tmp_path), "--out", str(tmp_path / "m"))
    assert r.returncode == 2
    assert str(tmp_path) in r.stderr and "manifest" in r.stderr


@pytest.mark.slow
def test_evaluate_writes_the_report_with_the_combined_set(cli, datasets, tmp_path):
    prim, comp = datasets
    out = tmp_path / "report"
    r = cli(
        "onboard",
        "recall",
        "evaluate",
        "--data",
        str(prim),
        "--data",
        str(comp),
        "--out",
        str(out),
        "--views",
        "pq,pe",
        "--techniques",
        "pca,sammon,sne",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    names = [d["name"] for d in doc["datasets"]]
    assert names == ["primitive", "complex", "combined"]
    combined = doc["datasets"][2]
    assert combined["n_objects"] == 18
    assert set(combined["errors"]) == {
        f"{v}/{t}" for v in ("pq", "pe") for t in ("pca", "sammon", "sne")
    }
    report = (out / "report.md").read_text()
    assert "Table 4.2" in report
    assert (out / "figures" / "errors_combined.png").stat().st_size > 1000
    results = json.loads((out / "results.json").read_text())
    assert len(results["results"]["datasets"]) == 3
    assert len(results["findings"]) == 5

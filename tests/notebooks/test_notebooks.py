"""The notebooks of ``notebooks/``: stored without outputs, and each executes as shipped (small defaults).

Each notebook runs in a fresh kernel of *this* interpreter (a kernelspec written to a temporary folder, so the
test does not depend on which ``python3`` kernelspec Jupyter would find) with the working directory in a
temporary folder, the Agg backend and one OpenMP thread (the default run sizes are tiny; on a shared 2-core
machine one thread is also much faster). A test may set parameters as papermill does: a cell with the
assignments is inserted after the cell tagged ``parameters``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[2]
NOTEBOOK_DIR = REPO / "notebooks"
KERNEL_NAME = "safemap-geo-test"
CELL_TIMEOUT_S = 240

# notebook -> (texts that must appear in the outputs, minimum number of PNG figures)
EXPECTED = {
    "01_camera_geometry": (
        [
            "ring order (left -> right): back | back left | front left | front | front right | back right",
            "of the cells unseen",
            "IPM mosaic",
        ],
        5,
    ),
    "02_synthroad": (["missing:CAM_FRONT", "corruption:camera_crash:moderate   view_mask", "dropped in"], 3),
    "03_gpvr_sampling": (["seam at column", "ray    sigma="], 4),
    "04_train_and_evaluate": (["| full |", "| missing:CAM_FRONT |", "training a tiny model"], 3),
    "05_real_data": (["nuScenes v1.0-mini", "Argoverse 2", "ring_front_center", "max |K - K_synthroad|"], 2),
    "06_sequences_and_persistent_failures": (["prev_T_ego", "persistent:CAM_BACK", "seen at t-1"], 4),
}
# parameters the tests set (the notebooks' defaults are for users): 04 trains its tiny model even where a
# `make demo` checkpoint exists
PARAMETERS = {"04_train_and_evaluate": {"CKPT_PATH": None, "TRAIN_STEPS": 20, "VAL_EVERY": 10}}


def _notebooks() -> list[Path]:
    return sorted(NOTEBOOK_DIR.glob("*.ipynb"))


@pytest.fixture(scope="module")
def kernel_specs(tmp_path_factory) -> KernelSpecManager:
    """A kernelspec that starts ``ipykernel`` with the interpreter running the tests."""
    root = tmp_path_factory.mktemp("kernels")
    spec_dir = root / KERNEL_NAME
    spec_dir.mkdir()
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "safemap-geo (tests)",
        "language": "python",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    return KernelSpecManager(kernel_dirs=[str(root)], ensure_native_kernel=False)


def _outputs(nb) -> tuple[str, int, list[str]]:
    """(all text outputs joined, number of PNG outputs, error names) of an executed notebook."""
    texts, pngs, errors = [], 0, []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.output_type == "stream":
                texts.append(out.text)
            elif out.output_type == "error":
                errors.append(f"{out.ename}: {out.evalue}")
            else:
                data = out.get("data", {})
                texts.append(data.get("text/markdown", "") + data.get("text/plain", ""))
                pngs += "image/png" in data
    return "\n".join(texts), pngs, errors


def test_every_notebook_is_tested():
    assert [p.stem for p in _notebooks()] == sorted(EXPECTED)


@pytest.mark.parametrize("path", _notebooks(), ids=lambda p: p.stem)
def test_notebook_is_stored_clean(path: Path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.cells[0].cell_type == "markdown", "a notebook starts with a markdown cell saying what it shows"
    assert "for real use" in nb.cells[0].source.lower(), (
        "the first cell says which parameters to change for real use"
    )
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and "parameters" in code[0].metadata.get("tags", []), (
        "the first code cell is tagged 'parameters'"
    )
    assert 10 <= len(nb.cells) <= 20
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None, (
            "outputs must be stripped before committing"
        )


def _execute(path: Path, cwd: Path, kernel_specs: KernelSpecManager, parameters: dict | None = None):
    """Run a notebook in a fresh kernel with ``cwd`` as its working directory; returns the executed
    notebook."""
    nb = nbformat.read(path, as_version=4)
    if parameters:
        at = next(i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])) + 1
        source = "\n".join(f"{k} = {v!r}" for k, v in parameters.items())
        nb.cells.insert(at, nbformat.v4.new_code_cell(source, metadata={"tags": ["injected-parameters"]}))
    km = KernelManager(kernel_name=KERNEL_NAME, kernel_spec_manager=kernel_specs)
    client = NotebookClient(
        nb, km=km, timeout=CELL_TIMEOUT_S, allow_errors=False, resources={"metadata": {"path": str(cwd)}}
    )
    client.execute()
    return nb


@pytest.fixture()
def notebook_env(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("OMP_NUM_THREADS", os.environ.get("OMP_NUM_THREADS", "1"))
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")


@pytest.mark.slow
@pytest.mark.parametrize("path", _notebooks(), ids=lambda p: p.stem)
def test_notebook_executes(path: Path, tmp_path: Path, kernel_specs: KernelSpecManager, notebook_env):
    nb = _execute(path, tmp_path, kernel_specs, PARAMETERS.get(path.stem))
    text, pngs, errors = _outputs(nb)
    assert not errors
    expected_texts, min_pngs = EXPECTED[path.stem]
    for expected in expected_texts:
        assert expected in text, f"{path.name}: missing output {expected!r}"
    assert pngs >= min_pngs, f"{path.name}: {pngs} figures, expected at least {min_pngs}"
    if path.stem == "04_train_and_evaluate":
        report = json.loads((tmp_path / "runs" / "notebook_04" / "report.json").read_text())
        conditions = [row["condition"] for row in report["results"]]
        assert conditions[0] == "full" and len(conditions) == 7
        assert all(0.0 <= row["mAP"] <= 1.0 for row in report["results"])
        assert (tmp_path / "runs" / "notebook_04" / "checkpoints" / "last.ckpt").is_file()


@pytest.mark.slow
def test_notebook_04_evaluates_a_safemap_checkpoint_with_gpvr_on_and_off(
    tmp_path: Path, kernel_specs, notebook_env, tiny_train_overrides
):
    import hydra

    from safemap_geo.lit.training import train
    from safemap_geo.utils.paths import config_dir

    run = tmp_path / "safemap-run"  # a tiny SafeMap, 2 steps, trained in this process (seconds)
    overrides = [
        *tiny_train_overrides,
        "model=safemap",
        "model.gpvr.num_heads=2",
        "model.gpvr.num_points=4",
        "module.view_masking.prob=1.0",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "model_name=tiny-safemap",
        f"paths.output_dir={run}",
    ]
    with hydra.initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        train(hydra.compose("train", overrides=overrides))
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    nb = _execute(
        NOTEBOOK_DIR / "04_train_and_evaluate.ipynb",
        cwd,
        kernel_specs,
        {"CKPT_PATH": str(run), "EVAL_SIZE": 2, "CONDITIONS": ["full", "missing:CAM_FRONT"]},
    )
    text, pngs, errors = _outputs(nb)
    assert not errors
    assert "evaluating the checkpoint" in text and "training a tiny model" not in text
    assert "| tiny-safemap (G-PVR off) | missing:CAM_FRONT |" in text and "| tiny-safemap | full |" in text
    assert pngs >= 3  # curves, table, pictures
    report = json.loads((cwd / "runs" / "notebook_04" / "report.json").read_text())
    rows = {(r["model"], r["condition"]): r for r in report["results"]}
    assert sorted(rows) == [
        ("tiny-safemap", "full"),
        ("tiny-safemap", "missing:CAM_FRONT"),
        ("tiny-safemap (G-PVR off)", "full"),
        ("tiny-safemap (G-PVR off)", "missing:CAM_FRONT"),
    ]
    assert {r["num_samples"] for r in rows.values()} == {2} and {r["step"] for r in rows.values()} == {2}
    assert not (cwd / "runs" / "notebook_04" / "checkpoints").exists()  # nothing trained

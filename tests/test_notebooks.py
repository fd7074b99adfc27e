"""The notebooks in notebooks/ execute end to end (on tiny budgets), so they cannot rot.

The three notebooks: 01_quickstart (env, default controller, render, plot), 02_tune_curves (small
Optuna study, curves, validation comparison), 03_ppo_gain_scheduling (short PPO training,
comparison). Each notebook reads its budgets from ``FOLLOW_NB_*`` environment variables in its
first cell (tagged ``parameters``); the kernel inherits them from this process. Outputs go to a
temporary folder (``FOLLOW_NB_OUT``), never into the repository.
"""

from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = ("01_quickstart.ipynb", "02_tune_curves.ipynb", "03_ppo_gain_scheduling.ipynb")
TINY = {
    "FOLLOW_NB_EPISODES": "1",
    "FOLLOW_NB_VAL_EPISODES": "1",
    "FOLLOW_NB_TRIALS": "2",
    "FOLLOW_NB_FAMILIES": "pillars",
    "FOLLOW_NB_WORKERS": "1",
    "FOLLOW_NB_TIMESTEPS": "256",
    "FOLLOW_NB_N_ENVS": "1",
}


def test_every_notebook_has_a_parameters_cell():
    for name in NOTEBOOKS:
        nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
        first_code = next(c for c in nb.cells if c.cell_type == "code")
        assert "parameters" in first_code.metadata.get("tags", []), name
        assert "FOLLOW_NB_OUT" in first_code.source, name


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, tmp_path, monkeypatch):
    for key, value in TINY.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setenv("FOLLOW_NB_OUT", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK_DIR)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, errors
    assert any(tmp_path.iterdir()), "the notebook wrote nothing to FOLLOW_NB_OUT"

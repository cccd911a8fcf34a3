"""The built-in networks take plain hyperparameters and keep the committed checkpoints' keys.

``plugins/_fno_net.py``, ``_deeponet_net.py`` and ``_laplace_net.py`` are built from ints
and strings, so they import nothing from their plugin (the plugin imports them: one
direction, no cycle); the paper checkpoints under ``leaderboards/paper/checkpoints``
hold exactly the parameters and buffers these networks have.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest
import torch
from lsbench_plugins._deeponet_net import DeepONetNet
from lsbench_plugins._fno_net import FNONet
from lsbench_plugins._laplace_net import LaplaceNet
from lsbench_plugins.deeponet import DeepONet
from lsbench_plugins.fno import FNO
from lsbench_plugins.laplace_mlp import LaplaceMLP

from lsbench.grid import age_grid
from lsbench.learned.model import NormalisedModel

ROOT = Path(__file__).resolve().parents[2]
PLUGINS = ROOT / "plugins"
CHECKPOINTS = ROOT / "leaderboards" / "paper" / "checkpoints"
NETS = {"_fno_net": "fno", "_deeponet_net": "deeponet", "_laplace_net": "laplace_mlp"}
APPROXIMATORS = {"fno": FNO, "deeponet": DeepONet, "laplace-mlp": LaplaceMLP}


def _imported(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth (functions, TYPE_CHECKING blocks), with
    relative imports resolved inside ``lsbench_plugins``."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = ("lsbench_plugins" + ("." + node.module if node.module else "")
                    if node.level else node.module or "")
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    return found


@pytest.mark.parametrize(("net", "plugin"), sorted(NETS.items()))
def test_a_network_module_imports_nothing_from_its_plugin(net: str, plugin: str) -> None:
    imports = _imported(PLUGINS / f"{net}.py")
    assert not {name for name in imports if name.startswith(f"lsbench_plugins.{plugin}")}
    assert f"lsbench_plugins.{net}" in _imported(PLUGINS / f"{plugin}.py")  # one way


def test_networks_are_built_from_plain_hyperparameters() -> None:
    fno = FNONet(3, width=8, modes=4, layers=2, head=16, transform="quadrature")
    deeponet = DeepONetNet(sensors=8, hidden=16, depth=2, trunk_hidden=8, basis=8)
    laplace = LaplaceNet(queries=8, hidden=16, depth=2)
    x = torch.rand(5, 3, 33, dtype=torch.float64)
    assert fno.double()(x).shape == (5,)
    assert len(fno.spectral) == 2 and fno.lift.out_features == 8
    out = deeponet.double()(torch.rand(5, 16, dtype=torch.float64),
                            torch.zeros(5, 1, dtype=torch.float64))
    assert out.shape == (5,) and deeponet.scale == pytest.approx(8**-0.5)
    assert laplace.double()(torch.rand(5, 8, dtype=torch.float64)).shape == (5,)
    with pytest.raises(TypeError):  # keywords only: no silent reordering
        LaplaceNet(8, 16, 2)


@pytest.mark.parametrize("name", sorted(APPROXIMATORS))
def test_committed_checkpoint_has_exactly_the_networks_parameters(name: str) -> None:
    folder = CHECKPOINTS / name / "seed-0"
    manifest = json.loads((folder / "checkpoint.json").read_text())
    grid = manifest["metadata"]["train_grid"]
    model = APPROXIMATORS[name](**manifest["options"])
    built = NormalisedModel(model._make_core(age_grid(grid["A"], grid["n"]), None), None)
    saved = torch.load(folder / "weights.pt", map_location="cpu", weights_only=True)
    shapes = {key: tuple(value.shape) for key, value in built.state_dict().items()}
    assert shapes == {key: tuple(value.shape) for key, value in saved.items()}

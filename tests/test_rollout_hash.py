"""The random-rollout hash of every shipped scenario is pinned: a change that alters any episode
(an observation, a reward, an ending, an info value, the global state) fails here on purpose.

If the change is meant to alter episodes, say so in its commit and the docs, and update
:data:`DIGESTS` with ``python scripts/rollout_hash.py``."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fleet.envs.scenario import shipped_scenarios

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "rollout_hash.py"

#: ``python scripts/rollout_hash.py`` (3 episodes, seed 0) on commit 70946cb; fleet_inspection
#: again on edb669e, where it took macro-moves of up to 8 cells (``flight.macro_cells``) and its
#: spares land (``targets.spares``); power_station added on the commit that ships it;
#: single_uav again where its distance term became ``octile`` (``rewards.distance``), and on the
#: commit where it took macro-moves of 8 that stop on drift and a length cost (issue 33), and
#: fleet_inspection again where it took the same recipe
DIGESTS = {
    "fleet_inspection": "9e5e8297aa388549e0b01ad1bf32f50c87539ab8071d79c26ae4865df014c7d3",
    "mesh_plant": "39517a128996688dfb4162ef323f1bafc0756b15ceaf8f6fc569e8ae3a045ded",
    "paper_fleet15": "146d9c4a2c8e6e49c8ebe0551f070d36409d42fef77151a48317bb318bf12e3c",
    "paper_single_uav": "f181a1e7b168b5f467effa3ed2cf89239069b3fe257752615e4ff8f39169a1d1",
    "power_station": "0a24181800b6478b5a3a9412cdddb9e46079c2213f3aae98905df0029e773a38",
    "single_uav": "0045faf1478507a19052c4e9193be9d12d3b71a7690c1c427868e9d47aeac1f9",
    "substation": "50fb272f675a64b58d2dc29128af2f7fc67d22d6d9d4d897a77a545486dcb46c",
    "wind_field": "5b89c6ce17505ab87aa0e3ed37fe7021aedfdfd47ca575540b9006b260468214",
}


def _script():
    spec = importlib.util.spec_from_file_location("rollout_hash", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_shipped_scenario_is_pinned():
    assert sorted(shipped_scenarios()) == sorted(DIGESTS)


@pytest.mark.parametrize("name", sorted(DIGESTS))
def test_random_rollouts_are_bitwise_those_pinned(name):
    assert _script().rollout_digest(name) == DIGESTS[name], (
        f"{name}: random-action episodes changed; if meant, update DIGESTS "
        "(python scripts/rollout_hash.py)"
    )


def test_the_digest_sees_a_changed_seed():
    script = _script()
    assert script.rollout_digest("single_uav", episodes=1, seed=1) != script.rollout_digest(
        "single_uav", episodes=1, seed=0
    )


#: numpy's dispatch targets with AVX-512 (its SVML kernels of exp, log, power, arctan2 ...);
#: disabling one a CPU lacks is a no-op, so the variable is safe on every x86-64 CPU
NO_AVX512 = "AVX512_SPR AVX512_ICL X86_V4"


def test_episodes_do_not_depend_on_numpys_avx512_kernels():
    """The same seed flies the same episode on every x86-64 CPU: with numpy's AVX-512 kernels
    switched off (as on a CPU without them, an AMD EPYC) the digests are those of this process.
    On a CPU without AVX-512 both runs take the same kernels, and the test shows nothing new."""
    names = ["single_uav", "power_station"]
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": NO_AVX512}
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--episodes", "1", *names],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    there = dict(line.split() for line in out.stdout.splitlines())
    assert there == {n: _script().rollout_digest(n, episodes=1) for n in names}

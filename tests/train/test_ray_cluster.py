"""A sweep on a two-node Ray cluster made on this machine: trials on both nodes, files back.

``ray.cluster_utils.Cluster`` starts a head node and a second node, one CPU each, as separate
raylets on this machine. The second node's workers set ``NLINK_SWEEP_SEND_FILES=1``
(:data:`train.sweep.backends.SEND_FILES_ENV`): they train in a temporary directory and send the
run's files to the driver, as a node of another machine does, while the head's workers write
into the sweep directory. Each trial's ``config.json`` names its node.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import pytest

from train import cli, sweep
from train.sweep.backends import NODE_KEY, SEND_FILES_ENV

pytestmark = [
    pytest.mark.skipif(
        find_spec("ray") is None or find_spec("rliable") is None,
        reason='ray or rliable is not installed: pip install -e ".[scale,stats]"',
    ),
    pytest.mark.ray,
    pytest.mark.slow,
]

ENV_ID = "NLinkChain-n10-cyclic-v0"


@pytest.fixture
def cluster() -> Iterator[Any]:
    """A head node and a second node, one CPU each; shut down whatever the test did."""
    import ray
    from ray.cluster_utils import Cluster

    made = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1},
        shutdown_at_exit=False,
        enable_token_auth=False,
    )
    try:
        made.add_node(num_cpus=1, env_vars={SEND_FILES_ENV: "1"})
        made.wait_for_nodes()
        yield made
    finally:
        if ray.is_initialized():
            ray.shutdown()
        made.shutdown()


def test_a_sweep_runs_trials_on_both_nodes_and_gets_their_files(
    cluster: Any, tmp_path: Path
) -> None:
    out = tmp_path / "sweep"
    argv = [
        "sweep", "--env-id", ENV_ID, "--algo", "ppo", "a2c", "sac", "td3", "--seed", "0",
        "--total-timesteps", "128", "--learning-starts", "64",
        "--episodes", "2", "--eval-max-cycles", "30",
        "--num-envs", "2", "--n-steps", "32", "--batch-size", "64", "--n-epochs", "1",
        "--net-arch", "8", "--curve-every", "64", "--curve-episodes", "2",
        "--backend", "ray", "--ray-address", cluster.address, "--workers", "2",
        "--no-progress", "--out", str(out),
    ]  # fmt: skip
    assert cli.main(argv) == 0
    with (out / sweep.RUNS_CSV).open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["algo"], r["seed"]) for r in rows] == [
        ("ppo", "0"), ("a2c", "0"), ("sac", "0"), ("td3", "0"),
    ]  # fmt: skip
    nodes = {}
    for row in rows:
        run_dir = out / row["run"]
        assert run_dir.parent == out / "runs" / ENV_ID
        config = json.loads((run_dir / "config.json").read_text())
        assert config["status"] == "trained"
        assert config["run_dir"] == str(run_dir)
        assert config["args"]["out_dir"] == str(run_dir.parent)
        for name in ("model.zip", "eval.csv", "eval.md", "episodes.csv", "curve.csv"):
            assert (run_dir / name).is_file(), (row["run"], name)
        nodes[row["run"]] = (config[NODE_KEY]["node_id"], config[NODE_KEY]["files"])
    head = cluster.head_node.node_id
    (second,) = (node.node_id for node in cluster.worker_nodes)
    # Both nodes ran trials; the second node's came back as files sent to the driver.
    assert {node for node, _ in nodes.values()} == {head, second}, nodes
    assert {(node, files) for node, files in nodes.values()} == {
        (head, "written"),
        (second, "sent"),
    }, nodes
    assert not list(out.glob(".nlink-train-sweep.token"))
    assert (out / "curves.csv").is_file() and (out / "figures" / f"curve__{ENV_ID}.png").is_file()

"""The distributed engine (exact.engines.distributed) on a real local Ray cluster started by this module (no mocks).

Expected numbers come from a second algorithm: the single-process engine (exact.engines.graph.compiled, itself
tested against the tree of sequences), run on the same problem in this process. The graph's sequence count is exact
and does not depend on merging, so it must be equal; values and gradients are sums in another order and to 1e-12.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exact import EngineOptions, compile_graph, evaluate
from exact.engines.distributed.cluster import RayCluster, WorkerLost
from exact.engines.distributed.graph import compile_distributed_graph
from exact.engines.distributed.sampling import estimate_distributed
from exact.engines.distributed.shard import owners
from exact.engines.graph.merge import merge_keys
from exact.engines.sampled import SAMPLE_CHUNK, estimate
from exact.errors import EnumerationTooLarge, InvalidArgument
from exact.examples import load_example
from exact.model.controllers import state_controller
from exact.testing.oracles import assert_same_values
from exact.testing.strategies import evaluation_cases

ray = pytest.importorskip("ray")  # in the [test] extra: installed, so this never skips there

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def cluster():
    with RayCluster(3) as local:
        yield local


def assert_same(got, want, tolerance: float = 1e-12) -> None:
    """The result protocol's values (exact.testing.oracles.assert_same_values, class probabilities included)."""
    assert got.engine == "distributed"
    assert_same_values(got, want, atol=tolerance)


def test_a_categorical_secret_equals_the_single_process_engine(cluster):
    """Language-based opacity with three classes of DFA states (k = 3): H(C | Y) and every P(C = c)."""
    problem = load_example("uav-ground-robot")
    opacity = problem.product.with_dfa_secret(problem.dfa.states, {"a": ["q0", "q1"], "b": ["q2"], "c": ["q3", "q4"]})
    controller = problem.controller(1)
    theta = np.random.default_rng(5).normal(size=controller.parameter_shape)
    graph = compile_distributed_graph(opacity, controller, 4, cluster, workers=2)
    try:
        got = graph.evaluate(theta)
        assert len(got.class_probabilities) == 3 and got.class_names == ("a", "b", "c")
        assert_same(got, compile_graph(opacity, controller, 4).evaluate(theta))
    finally:
        graph.close()


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_equals_the_single_process_engine_on_the_example(cluster, semantics):
    problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
    controller = problem.controller()
    theta = np.random.default_rng(4).normal(size=controller.parameter_shape)
    single = compile_graph(problem.product, controller, 6)
    gradients = ("true", "biased") if semantics == "authors-code" else ("true",)
    for workers in (1, 2, 3):
        graph = compile_distributed_graph(problem.product, controller, 6, cluster, workers=workers)
        try:
            assert graph.nodes == single.nodes and graph.groups == single.groups
            assert graph.layer_nodes[0] == [1] + [0] * (workers - 1)
            for gradient in gradients:
                for point in (theta, np.zeros_like(theta)):  # compile once, evaluate many
                    assert_same(
                        graph.evaluate(point, alpha=0.7, gradient=gradient),
                        single.evaluate(point, alpha=0.7, gradient=gradient),
                    )
        finally:
            graph.close()


@settings(max_examples=6, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_equals_the_single_process_engine_on_random_models(cluster, data):
    case = data.draw(evaluation_cases(max_horizon=4))
    workers = data.draw(st.integers(1, 3))
    single = compile_graph(case.product, case.controller, case.horizon)
    graph = compile_distributed_graph(case.product, case.controller, case.horizon, cluster, workers=workers)
    try:
        assert_same(graph.evaluate(case.theta), single.evaluate(case.theta))
        psi = case.controller.action_probabilities(case.theta)
        assert graph.sequences(psi) == single.sequences(psi)
    finally:
        graph.close()


def test_the_package_never_imports_ray_by_itself():
    # The single-process engines need nothing of the extra: importing exact, or even the distributed engine's
    # modules, loads no Ray (the cluster imports it when one is started).
    modules = ", ".join(f"exact.engines.distributed.{name}" for name in ("cluster", "graph", "sampling", "shard"))
    code = f"import sys, exact, {modules}, exact.cli; print('ray' in sys.modules)"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT)
    )
    assert done.stdout.strip() == "False", done.stderr


def test_rows_that_merge_have_one_owner_in_either_representation():
    # The routing hash against the merge rule itself (exact.engines.graph.compiled.merge_keys), on rows with repeats
    # and rows 1e-14 apart (which merge), dense and CSR: every merged group has one owner, the same in both
    # representations.
    rng = np.random.default_rng(8)
    rows = rng.random((200, 30))
    rows[rows < 0.6] = 0.0
    rows[:, 0] += 0.01
    rows /= rows.sum(axis=1)[:, None]
    nudged = rows.copy()
    nudged[:, 0] += 1e-14 * (rows[:, 0] > 0)
    batch = np.concatenate([rows, nudged, rows[::-1]])
    memory = np.concatenate([np.arange(200) % 3, np.arange(200) % 3, (np.arange(200) % 3)[::-1]])
    node, first = merge_keys(memory, batch)
    assert 200 <= len(first) < 220  # the copies merge (a nudged entry may cross a rounding boundary: its own node)
    for workers in (2, 3, 5):
        dense = owners(memory, batch, workers)
        csr = sp.csr_array(batch)
        csr.eliminate_zeros()
        assert np.array_equal(owners(memory, csr, workers), dense)
        assert all(len(set(dense[node == k])) == 1 for k in range(len(first)))
        assert len(set(dense.tolist())) == workers  # and the hash spreads them


def test_a_deterministic_policy_counts_only_its_sequences(cluster):
    # psi with exact zeros: the count runs over the active groups only (second pass, as in exact.engines.graph.compiled)
    problem = load_example("uav-ground-robot")
    controller = problem.controller()
    graph = compile_distributed_graph(problem.product, controller, 5, cluster, workers=2)
    try:
        psi = np.zeros(controller.parameter_shape)
        psi[:, 0] = 1.0
        assert graph.sequences(psi) == compile_graph(problem.product, controller, 5).sequences(psi)
        assert graph.sequences(psi) < graph.sequences()
    finally:
        graph.close()


def test_the_engine_entry_point(cluster):
    # One Ray connection a process: evaluate(engine="distributed") joins the module's cluster (the CLI test below
    # starts and stops its own); the same Evaluation as the merged engine.
    problem = load_example("uav-ground-robot")
    controller = problem.controller()
    theta = np.random.default_rng(3).normal(size=controller.parameter_shape)
    reports = []
    got = evaluate(
        problem.product,
        controller,
        theta,
        5,
        engine=EngineOptions(engine="distributed", workers=2, progress=reports.append),
    )
    assert_same(got, evaluate(problem.product, controller, theta, 5))
    assert [r.layer for r in reports] == [1, 2, 3, 4, 5] and all(len(r.nodes) == 2 for r in reports)
    assert sum(r.bytes for r in reports) > 0
    with pytest.raises(InvalidArgument, match="workers and address are options of engine='distributed'"):
        evaluate(problem.product, controller, theta, 5, engine=EngineOptions(workers=2))


def test_spills_edges_to_disk_past_the_budget_and_still_agrees(cluster, tmp_path):
    problem = load_example("uav-ground-robot")
    controller = problem.controller()
    theta = np.random.default_rng(1).normal(size=controller.parameter_shape)
    # about 200 KB of edges a worker at T = 8: past 50 KB, each new layer goes to disk
    graph = compile_distributed_graph(
        problem.product, controller, 8, cluster, workers=2, spill_after=50_000, spill_directory=tmp_path
    )
    try:
        stats = graph.stats()
        assert all(s["spilled_bytes"] > 100_000 for s in stats)
        assert all(s["resident_bytes"] <= 50_000 for s in stats)
        assert list(tmp_path.rglob("*.npy"))
        assert_same(graph.evaluate(theta), compile_graph(problem.product, controller, 8).evaluate(theta))
    finally:
        graph.close()
    assert not list(tmp_path.rglob("*.npy"))  # close removes the spilled files


def test_budgets_are_refused_up_front_per_worker(cluster):
    problem = load_example("uav-ground-robot")
    controller = problem.controller()
    with pytest.raises(EnumerationTooLarge, match="per-worker memory budget of 1 MB") as refused:
        compile_distributed_graph(problem.product, controller, 14, cluster, workers=2, max_memory=2**20)
    assert refused.value.estimate > 2**20
    with pytest.raises(EnumerationTooLarge, match="over the budget of 1,000 \\(max_nodes\\)"):
        compile_distributed_graph(problem.product, controller, 14, cluster, workers=3, max_nodes=1000)
    with pytest.raises(InvalidArgument, match="workers must be a whole number >= 1"):
        compile_distributed_graph(problem.product, controller, 3, cluster, workers=0)
    # a controller on the product's states makes beliefs depend on theta: refused before any worker builds
    with pytest.raises(InvalidArgument, match="depend on theta"):
        compile_distributed_graph(problem.product, state_controller(problem.product), 3, cluster, workers=2)


def test_the_optimizers_run_on_a_distributed_graph(cluster):
    """minimize_objective(graph=<distributed graph>): every iteration is only the sharded passes; the run equals
    the single-process one (same iterates to rounding), and the rounded policy is evaluated on the same shards."""
    from exact.optimize.minimize import StochasticOptimumWarning, minimize_objective

    problem = load_example("uav-ground-robot")
    controller = problem.controller()
    graph = compile_distributed_graph(problem.product, controller, 4, cluster, workers=2)
    try:
        got = minimize_objective(problem.product, controller, 4, graph=graph, options={"maxiter": 8})
        with pytest.warns(StochasticOptimumWarning):  # 8 iterations: not saturated
            rounded = graph.with_controller(got.deterministic_policy()).evaluate(np.zeros(0))
    finally:
        graph.close()
    want = minimize_objective(problem.product, controller, 4, options={"maxiter": 8})
    assert got.nfev == want.nfev and abs(got.fun - want.fun) < 1e-10
    assert np.max(np.abs(got.x - want.x)) < 1e-6
    with pytest.warns(StochasticOptimumWarning):
        single = compile_graph(problem.product, controller, 4).with_controller(want.deterministic_policy())
    assert abs(rounded.objective - single.evaluate(np.zeros(0)).objective) < 1e-12


def test_sampled_estimates_are_byte_identical_for_any_number_of_workers(cluster):
    problem = load_example("uav-ground-robot")
    controller = problem.controller()
    theta = np.random.default_rng(2).normal(size=controller.parameter_shape)
    samples = 3 * SAMPLE_CHUNK + 77  # four chunks, shared out unevenly
    single = estimate(problem.product, controller, theta, 4, samples=samples, rng=5, baseline="leave-one-out")
    for workers in (1, 2, 3):
        got = estimate_distributed(
            problem.product,
            controller,
            theta,
            4,
            cluster,
            workers=workers,
            samples=samples,
            rng=5,
            baseline="leave-one-out",
        )
        assert got.to_dict() == single.to_dict()
        assert got.entropy_gradient_nats.tobytes() == single.entropy_gradient_nats.tobytes()
    other = estimate(problem.product, controller, theta, 4, samples=samples, rng=6, baseline="leave-one-out")
    assert other.entropy_nats != single.entropy_nats  # the seed matters


def test_a_worker_killed_during_a_layer_is_named(cluster):
    # (last of the tests on the module's cluster: a lost worker makes the cluster start fresh ones)
    problem = load_example("uav-ground-robot")
    controller = problem.controller()

    def kill_worker_1(report):
        if report.layer == 2:
            os.kill(report.pids[1], signal.SIGKILL)

    with pytest.raises(WorkerLost, match="worker 1 of 3 was lost during layer 3 of the construction") as lost:
        compile_distributed_graph(problem.product, controller, 8, cluster, workers=3, progress=kill_worker_1)
    assert (lost.value.layer, lost.value.worker) == (3, 1)
    # ... and during an evaluation: the first layer of the forward pass
    graph = compile_distributed_graph(problem.product, controller, 5, cluster, workers=2)
    os.kill(graph.reports[-1].pids[1], signal.SIGKILL)
    time.sleep(1.0)
    with pytest.raises(WorkerLost, match="worker 1 of 2 was lost during layer 0 of the evaluation"):
        graph.evaluate(np.zeros(controller.parameter_shape))
    graph.close()


def cluster_processes(root: psutil.Process) -> list[psutil.Process]:
    try:
        return [p for p in root.children(recursive=True)]
    except psutil.Error:
        return []


def test_an_interrupted_command_leaves_no_process_behind(tmp_path):
    # Ctrl-C in the middle of the build (SIGTERM takes the same path: the command turns it into KeyboardInterrupt)
    command = [
        sys.executable,
        "-m",
        "exact",
        "evaluate",
        "--engine",
        "distributed",
        "--workers",
        "2",
        "--horizon",
        "14",
        "--force",
    ]
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    process = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    root = psutil.Process(process.pid)
    seen: dict[int, psutil.Process] = {}
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:  # until the workers are up
        for p in cluster_processes(root):
            seen[p.pid] = p
        try:
            if (
                sum(
                    "_Worker" in " ".join(p.cmdline()) or p.name() == "ray::_Worker"
                    for p in seen.values()
                    if p.is_running()
                )
                >= 2
            ):
                break
        except psutil.Error:
            pass
        time.sleep(0.2)
    assert process.poll() is None, process.communicate()
    time.sleep(2.0)  # a layer or two into the build
    for p in cluster_processes(root):
        seen[p.pid] = p
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=120)
    alive = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        alive = [p for p in seen.values() if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        if not alive:
            break
        time.sleep(0.5)
    assert not alive, [(p.pid, p.name()) for p in alive]
    assert len(seen) >= 3  # the cluster's daemons and the two workers were there


def test_command_line_misuse_is_refused_by_name(capsys):
    from exact.cli import main

    assert main(["evaluate", "--workers", "2", "--horizon", "2"]) == 2
    assert "--workers goes with --engine distributed" in capsys.readouterr().err
    assert main(["evaluate", "--engine", "distributed", "--horizon", "2"]) == 2
    assert "needs one of --workers N (a local cluster) or --address HOST:PORT" in capsys.readouterr().err
    assert main(["optimize", "--engine", "distributed", "--horizon", "2"]) == 2  # not the tree engine in its place
    assert "needs one of --workers N (a local cluster) or --address HOST:PORT" in capsys.readouterr().err
    assert main(["optimize", "--workers", "2", "--horizon", "2"]) == 2
    assert "--workers goes with --engine distributed" in capsys.readouterr().err
    assert main(["optimize", "--engine", "distributed", "--workers", "2", "--gradient", "sampled"]) == 2
    assert "--gradient sampled draws its samples in this process" in capsys.readouterr().err


def test_the_command_line_optimizes_on_a_distributed_graph(cluster, capsys):
    """optimize --engine distributed --workers 2: the graph compiled once over the cluster, the same L-BFGS-B run
    as in one process (the same number of evaluations, every history entry equal to 1e-12)."""
    from exact.cli import main

    runs = {}
    for name, extra in (("distributed", ["--engine", "distributed", "--workers", "2"]), ("merged", [])):
        assert main(["optimize", *extra, "--horizon", "3", "--iterations", "6", "--json"]) == 0
        runs[name] = json.loads(capsys.readouterr().out)
    got, want = runs["distributed"], runs["merged"]
    assert got["engine"] == "distributed" and want["engine"] == "merged"
    assert got["evaluations"] == want["evaluations"] and len(got["history"]) == len(want["history"])
    for a, b in zip(got["history"], want["history"], strict=True):
        assert a["objective"] == pytest.approx(b["objective"], abs=1e-12)
    assert got["success_probability"] == pytest.approx(want["success_probability"], abs=1e-12)

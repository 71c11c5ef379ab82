"""Data-parallel A2C (``jaxplore.training.distributed``): 4 devices and 2 processes x 2 devices
train exactly as one device, checkpoints cross between them.

JAX fixes the device count when it starts, so the multi-device runs are subprocesses (this file
run as a script: ``python tests/test_distributed.py ROLE OUT``) with
``XLA_FLAGS=--xla_force_host_platform_device_count=N``, each under a timeout; they dump parameters
as ``.npz`` files that the tests compare. Two launches in all, to keep compiles few:

- ``processes``: 2 processes on 127.0.0.1, 2 CPU devices each (4 in the mesh), joined through the
  ``JAXPLORE_*`` environment variables; 2 updates, then both resume from process 0's checkpoint to
  4 updates.
- ``devices``: one process with 4 devices: the single-device reference (2 updates, resumed to 4),
  the 4-device run, the 4-device run resumed from the single-device checkpoint, the single-device
  run resumed from the 2-process checkpoint, and XLA's cost analysis of the compiled updates.

The toy environment and a tiny network keep the compiles short.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
FACTORY = "tests.toy_env:make"
ENV_CONFIG = {"i_max": 3}
N_ENVS = 8  # divisible by 4 devices
TOL = dict(rtol=1e-5, atol=2e-6)  # float rounding: sums over devices vs over one batch
TIMEOUT_S = 420  # per launch: a hang fails the test instead of stalling CI

pytestmark = pytest.mark.slow


def train_config(**changes):
    from jaxplore.policy import NetworkConfig
    from jaxplore.training.config import TrainConfig

    net = NetworkConfig(conv_features=(4,), skip_features=0, dense_features=8, lstm_features=8)
    base = dict(
        n_envs=N_ENVS, updates=4, lr=1e-3, checkpoint_every=2, eval_every=0, n_eval_worlds=2, network=net
    )
    return TrainConfig(**{**base, **changes})


# ------------------------------------------------------------------------ the subprocess side


def _flat_params(params) -> dict:
    import jax

    return {jax.tree_util.keystr(p): np.asarray(x) for p, x in jax.tree_util.tree_leaves_with_path(params)}


def _worker(role: str, out: Path) -> None:
    import jax

    from jaxplore.training import distributed
    from jaxplore.training.checkpoint import load_checkpoint
    from jaxplore.training.run import make_env, run_training

    env = make_env(FACTORY, ENV_CONFIG)

    def run(cfg, run_dir, parallel="auto", resume=False):
        return run_training(
            env, cfg, run_dir, env_config=ENV_CONFIG, env_factory=FACTORY, resume=resume,
            progress=False, plot=False, parallel=parallel,
        )  # fmt: skip

    def dump(name, params):
        np.savez(out / f"{name}.npz", **_flat_params(params))

    if role == "processes":
        distributed.initialize(distributed.cluster_spec(), timeout_s=120)  # from the JAXPLORE_* variables
        from jax.experimental import multihost_utils

        rank = jax.process_index()
        info = {
            "processes": jax.process_count(),
            "devices": jax.device_count(),
            "local": jax.local_device_count(),
        }
        # Process 1 gets a folder of its own for the fresh run: it must write nothing there.
        # eval_every and minutes exercise process 0's test agent and the shared stop decision.
        fresh = run(
            train_config(updates=2, eval_every=2, minutes=60.0), out / ("mp" if rank == 0 else "mp_p1")
        )
        dump(f"mp_fresh_p{rank}", fresh.params)
        multihost_utils.sync_global_devices("checkpoint written")  # process 0 has written it
        if rank == 0:
            shutil.copytree(out / "mp", out / "mp_at2")
        resumed = run(train_config(updates=4), out / "mp", resume=True)
        dump(f"mp_resumed_p{rank}", resumed.params)
        info["summary_devices"] = resumed.summary["devices"]
        (out / f"mp_info_p{rank}.json").write_text(json.dumps(info))
    elif role == "devices":
        from jaxplore.training.distributed import DataParallel

        info = {"devices": jax.device_count()}
        single = run(train_config(updates=2), out / "single", parallel=None)
        dump("single_2", single.params)
        shutil.copytree(out / "single", out / "single_at2")
        dump("single_4", run(train_config(), out / "single", parallel=None, resume=True).params)
        sharded = run(train_config(), out / "sharded")  # "auto": 4 devices -> data-parallel
        info["sharded_summary_devices"] = sharded.summary["devices"]
        dump("sharded_4", sharded.params)
        dump("sharded_from_single", run(train_config(), out / "single_at2", resume=True).params)
        shutil.copytree(out / "mp_at2", out / "single_resumes_mp")
        dump(
            "single_from_mp",
            run(train_config(), out / "single_resumes_mp", parallel=None, resume=True).params,
        )
        # Work per device (XLA's cost analysis of the compiled update): split, not replicated.
        from jaxplore.training import compiled

        cfg, dp = train_config(), DataParallel()
        ts, runner = compiled.init_a2c(env, cfg)(jax.random.PRNGKey(0))
        ts_d, runner_d = dp.init(env, cfg)(jax.random.PRNGKey(0))
        flops = lambda c: float(
            (c.cost_analysis() if isinstance(c.cost_analysis(), dict) else c.cost_analysis()[0])["flops"]
        )
        step = dp.grad_step(env, cfg).lower(ts_d.params, runner_d).compile()  # the run's compile, cached
        info["flops_single"] = flops(compiled.grad_step(env, cfg).lower(ts.params, runner).compile())
        info["flops_per_device"] = flops(step)
        info["hlo_all_reduce"] = "all-reduce" in step.as_text()
        try:
            run(train_config(n_envs=6), out / "bad")
        except ValueError as e:
            info["n_envs_error"] = str(e)
        info["checkpoint_update_sharded"] = load_checkpoint(out / "sharded").update
        (out / "devices_info.json").write_text(json.dumps(info))
    else:
        raise SystemExit(f"unknown role {role!r}")


# ------------------------------------------------------------------------ the pytest side


def _env(n_devices: int, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAXPLORE_")}
    flags = env.get("XLA_FLAGS", "").replace(
        "--xla_force_host_platform_device_count", "--ignored_device_count"
    )
    env.update(
        XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count={n_devices}".strip(),
        JAX_PLATFORMS="cpu",
        PYTHONPATH=os.pathsep.join([str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])),
        **extra,
    )
    return env


def _launch(role: str, out: Path, env: dict) -> subprocess.Popen:
    log = open(out / f"{role}-{env.get('JAXPLORE_PROCESS_ID', 'x')}.log", "w")
    return subprocess.Popen(
        [sys.executable, __file__, role, str(out)], cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT
    )


def _wait(procs: list[subprocess.Popen], out: Path) -> None:
    """Wait for every process (all killed at the timeout); fail with the logs if any failed."""
    try:
        for p in procs:
            p.wait(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pass
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    if any(p.returncode != 0 for p in procs):
        logs = "\n".join(f"--- {f.name}\n{f.read_text()[-3000:]}" for f in sorted(out.glob("*.log")))
        pytest.fail(f"worker exit codes {[p.returncode for p in procs]} (timeout {TIMEOUT_S} s):\n{logs}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    """Both launches, in order (the 4-device one resumes the 2-process checkpoint)."""
    out = tmp_path_factory.mktemp("distributed")
    port = _free_port()
    procs = [
        _launch(
            "processes",
            out,
            _env(
                2,
                JAXPLORE_COORDINATOR=f"127.0.0.1:{port}",
                JAXPLORE_NUM_PROCESSES="2",
                JAXPLORE_PROCESS_ID=str(i),
            ),
        )  # fmt: skip
        for i in range(2)
    ]
    _wait(procs, out)
    _wait([_launch("devices", out, _env(4))], out)
    return out


def _load(out: Path, name: str) -> dict:
    with np.load(out / f"{name}.npz") as f:
        return dict(f)


def _assert_close(a: dict, b: dict, exact: bool = False) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if exact:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else:
            np.testing.assert_allclose(a[k], b[k], err_msg=k, **TOL)


def test_four_devices_train_as_one(out):
    info = json.loads((out / "devices_info.json").read_text())
    assert info["devices"] == 4 and info["sharded_summary_devices"] == 4
    single, sharded = _load(out, "single_4"), _load(out, "sharded_4")
    _assert_close(sharded, single)
    initial_moved = any(not np.allclose(single[k], _load(out, "single_2")[k]) for k in single)
    assert initial_moved  # the updates did change the parameters (the comparison is not vacuous)
    # The batch is really split: each device does about a quarter of the work (XLA's cost
    # analysis), and the gradient is all-reduced inside the compiled step.
    assert info["flops_single"] / info["flops_per_device"] > 3.0, info
    assert info["hlo_all_reduce"]


def test_n_envs_must_divide_by_the_device_count(out):
    msg = json.loads((out / "devices_info.json").read_text())["n_envs_error"]
    assert "n_envs (6)" in msg and "4 devices" in msg


def test_two_processes_train_together_and_as_one_device(out):
    infos = [json.loads((out / f"mp_info_p{i}.json").read_text()) for i in range(2)]
    assert all(i["processes"] == 2 and i["devices"] == 4 and i["local"] == 2 for i in infos)
    for stage in ("fresh", "resumed"):
        _assert_close(_load(out, f"mp_{stage}_p0"), _load(out, f"mp_{stage}_p1"), exact=True)  # replicated
    _assert_close(_load(out, "mp_fresh_p0"), _load(out, "single_2"))  # 2 updates
    _assert_close(_load(out, "mp_resumed_p0"), _load(out, "single_4"))  # resumed on 2 processes to 4


def test_checkpoints_written_once_and_cross_between_set_ups(out):
    from jaxplore.training.checkpoint import load_checkpoint, load_policy

    # Process 1 wrote nothing; process 0 wrote the whole run, logs included.
    assert not (out / "mp_p1").exists() or not any((out / "mp_p1").iterdir())
    ck = load_checkpoint(out / "mp_at2")
    assert ck.update == 2 and ck.extra["processes"] == 2 and ck.extra["devices"] == 4
    assert ck.raw["runner"] is not None  # the whole batch's environments, gathered from both processes
    rows = (out / "mp" / "train.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3", "4"]
    assert (
        len((out / "mp_at2" / "test_agent.csv").read_text().splitlines()) == 1 + 2
    )  # process 0's test agent
    # A single-device process reads it (this one) ...
    _, params, env_cfg = load_policy(out / "mp")
    assert env_cfg == ENV_CONFIG
    _assert_close(_flat_params(params), _load(out, "single_4"))
    # ... resumes it exactly, and a 4-device run resumes a single-device checkpoint.
    _assert_close(_load(out, "single_from_mp"), _load(out, "single_4"))
    _assert_close(_load(out, "sharded_from_single"), _load(out, "single_4"))


def test_cluster_spec_from_flags_and_environment():
    from jaxplore.training.distributed import ClusterSpec, cluster_spec

    env = {"JAXPLORE_COORDINATOR": "10.0.0.1:1234", "JAXPLORE_NUM_PROCESSES": "4", "JAXPLORE_PROCESS_ID": "3"}
    assert cluster_spec(environ=env) == ClusterSpec("10.0.0.1:1234", 4, 3)
    assert cluster_spec(process_id=1, environ=env) == ClusterSpec("10.0.0.1:1234", 4, 1)  # a flag wins
    assert cluster_spec(environ={}) == ClusterSpec()
    for kwargs, match in [
        (dict(coordinator="10.0.0.1"), "HOST:PORT"),
        (dict(coordinator="h:1", num_processes=2), "process-id"),
        (dict(coordinator="h:1", num_processes=2, process_id=2), r"\[0, 2\)"),
        (dict(coordinator="h:1", num_processes=0, process_id=0), ">= 1"),
        (dict(num_processes=2, process_id=0), "without a coordinator"),
    ]:
        with pytest.raises(ValueError, match=match):
            cluster_spec(environ={}, **kwargs)
    with pytest.raises(ValueError, match="integer"):
        cluster_spec(environ={**env, "JAXPLORE_NUM_PROCESSES": "two"})


def test_single_device_backend_has_the_data_parallel_methods():
    """The training loop calls one set of methods on either set-up (no branch on data-parallel);
    on one device they are the plain compiled functions and no-op placements."""
    import inspect

    import jax.numpy as jnp

    from jaxplore.training import compiled, distributed
    from jaxplore.training.distributed import DataParallel, SingleDevice
    from jaxplore.training.run import make_env

    for name in (
        "check",
        "init",
        "init_runner",
        "grad_step",
        "apply",
        "put_state",
        "put_runner",
        "to_host",
        "local",
        "agree",
        "checkpoint_info",
    ):
        dp, one = (
            inspect.signature(getattr(DataParallel, name)),
            inspect.signature(getattr(SingleDevice, name)),
        )
        assert list(dp.parameters) == list(one.parameters), name
    one = SingleDevice()
    assert (one.n_devices, one.process_count, one.is_main, one.checkpoint_info()) == (1, 1, True, {})
    env, cfg = make_env(FACTORY, ENV_CONFIG), train_config()
    assert one.grad_step(env, cfg) is compiled.grad_step(env, cfg)  # the cached jit itself
    assert one.apply(cfg) is compiled.apply(cfg) and one.init(env, cfg) is compiled.init_a2c(env, cfg)
    tree = {"x": jnp.arange(3.0)}
    assert one.put_state(tree) is tree and one.put_runner(tree) is tree and one.local(tree) is tree
    host = one.to_host(tree)["x"]
    assert isinstance(host, np.ndarray) and host.tolist() == [0.0, 1.0, 2.0]
    assert one.agree(1) is True and one.agree(0) is False
    assert isinstance(distributed.backend(None, cfg), SingleDevice)
    assert isinstance(distributed.backend("auto", cfg.replace(mode="a3c")), SingleDevice)  # A3C: one process


def test_cli_rejects_a_bad_cluster_before_starting_jax(capsys):
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from train.__main__ import main

    assert main(["--coordinator", "nohost", "--num-processes", "2", "--process-id", "0"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err


if __name__ == "__main__":
    _worker(sys.argv[1], Path(sys.argv[2]))

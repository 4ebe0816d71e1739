"""Starting jaxcal: ``import jaxcal`` and ``jaxcal --help`` without JAX, the lazy public names,
and the persistent compilation cache of the command line and the experiments (its folder, its
off switch, its hits in a second process, two processes writing it at once)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import jaxcal
from jaxcal import _cache

REPO = Path(__file__).resolve().parents[2]


def _python(code: str, env: dict | None = None, timeout: float = 300) -> str:
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
        env={**os.environ, **(env or {})},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_import_jaxcal_and_cli_help_do_not_import_jax_or_mujoco():
    out = _python(
        "import sys, contextlib, io\n"
        "import jaxcal\n"
        "mods = {m: m in sys.modules for m in ('jax', 'mujoco', 'equinox', 'optax')}\n"
        "from jaxcal.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "help_mods = {m: m in sys.modules for m in ('jax', 'mujoco', 'equinox', 'optax')}\n"
        "print(mods, help_mods, 'calibrate' in buf.getvalue())\n"
    )
    none = "{'jax': False, 'mujoco': False, 'equinox': False, 'optax': False}"
    assert out.strip() == f"{none} {none} True"


def test_the_lazy_names_are_the_modules_own():
    from jaxcal.kinematics import ForwardKinematics, IKSolver
    from jaxcal.refine.solve import Refinement
    from jaxcal.robot import load_nico

    assert jaxcal.IKSolver is IKSolver and jaxcal.ForwardKinematics is ForwardKinematics
    assert jaxcal.load_nico is load_nico
    import jaxcal.refine as refine

    assert refine.Refinement is Refinement
    assert {"IKSolver", "load_nico", "load_predictor", "JaxcalError"} <= set(dir(jaxcal))
    assert jaxcal.kinematics.fk.__name__ == "jaxcal.kinematics.fk"  # a subpackage as attribute
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        jaxcal.nope  # noqa: B018
    with pytest.raises(ImportError):
        exec("from jaxcal import nope")


def test_a_subcommand_still_runs_and_reports_a_users_mistake(tmp_path, capsys):
    from jaxcal.cli import main

    assert main(["lint", str(tmp_path / "missing.urdf")]) == 2
    assert "missing.urdf" in capsys.readouterr().err


def test_the_cache_folder_follows_xdg_and_the_switch(tmp_path):
    home = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert _cache.cache_dir(home) == tmp_path / "xdg" / "jaxcal" / "xla"
    assert _cache.cache_dir({}) == Path.home() / ".cache" / "jaxcal" / "xla"
    for off in ("off", "0", "false", "no", "OFF"):
        assert _cache.cache_dir({**home, _cache.ENV: off}) is None
    assert _cache.cache_dir({**home, _cache.ENV: "on"}) == tmp_path / "xdg" / "jaxcal" / "xla"
    assert _cache.cache_dir({_cache.ENV: str(tmp_path / "mine")}) == tmp_path / "mine"


PROGRAM = """
import json, sys
import jaxcal
from jaxcal._cache import use_compilation_cache
import jax, jax.numpy as jnp
from jax import monitoring
counts = {"compiled": 0, "hits": 0}
def on_duration(event, duration, **kw):  # a program compiled or loaded from the cache
    if event == "/jax/core/compile/backend_compile_duration":
        counts["compiled"] += 1
def on_event(event, **kw):
    if event == "/jax/compilation_cache/cache_hits":
        counts["hits"] += 1
        counts["compiled"] -= 1
monitoring.register_event_duration_secs_listener(on_duration)
monitoring.register_event_listener(on_event)
folder = use_compilation_cache()
y = jax.jit(lambda x: jnp.sin(x) @ x.T + K)(jnp.ones((40, 40)))
print(json.dumps({"folder": str(folder), "y": float(y[0, 0]), **counts}))
"""


def _run_program(env: dict, k: int = 1) -> dict:
    clean = {"JAX_COMPILATION_CACHE_DIR": "", **env}  # not the test session's own cache
    return json.loads(_python(PROGRAM.replace("K)", f"{k})"), clean).strip().splitlines()[-1])


def test_a_second_process_loads_what_the_first_compiled(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg"), _cache.ENV: ""}
    first, second = _run_program(env), _run_program(env)
    folder = tmp_path / "xdg" / "jaxcal" / "xla"
    assert first["folder"] == str(folder) and first["compiled"] >= 1 and first["hits"] == 0
    assert second["hits"] >= 1 and second["compiled"] == 0 and second["y"] == first["y"]
    assert any(folder.iterdir())
    assert folder.stat().st_mode & 0o077 == 0  # private: JAX runs what it finds there


def test_off_leaves_no_cache_and_compiles_each_time(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg"), _cache.ENV: "off"}
    first, second = _run_program(env), _run_program(env)
    assert first["folder"] == "None" and second["compiled"] >= 1 and second["hits"] == 0
    assert not (tmp_path / "xdg").exists()


def test_several_processes_at_once_share_one_folder(tmp_path):
    """Four processes compile and write the same programs into one folder at the same moment
    (JAX's file lock around every read and write); each gets the right answer, and a fifth then
    finds every program there."""
    env = {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": "",
        _cache.ENV: str(tmp_path / "shared"),
    }
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", PROGRAM.replace("K)", f"{k % 2})")],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
            env=env,
        )
        for k in range(4)
    ]
    outs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr[-3000:]
        assert "Error reading persistent compilation cache" not in stderr
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    assert {o["y"] for o in outs[0::2]} == {outs[0]["y"]} and outs[0]["y"] != outs[1]["y"]
    for k in (0, 1):
        again = _run_program({_cache.ENV: str(tmp_path / "shared")}, k=k)
        assert again["compiled"] == 0 and again["hits"] >= 1 and again["y"] == outs[k]["y"]


def test_the_command_line_turns_the_cache_on(tmp_path):
    """``jaxcal twin profile`` (a subcommand that starts JAX) in a fresh process: the cache
    folder is made where the environment says."""
    folder = tmp_path / "cache"
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal", "twin", "profile", "-o", str(tmp_path / "p.toml")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
        env={**os.environ, "JAX_COMPILATION_CACHE_DIR": "", _cache.ENV: str(folder)},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert folder.is_dir() and (tmp_path / "p.toml").exists()


def test_worker_processes_use_the_folder_as_their_parent_does(tmp_path):
    """The paper experiment's workers share its cache folder with the settings it has (one
    process that evicts beside one that does not breaks JAX's eviction: it expects access
    times only evicting processes write)."""
    code = (
        "import json\n"
        "import jaxcal\n"
        "from jaxcal._cache import current_settings, use_compilation_cache\n"
        "from jaxcal.experiments.workers import worker_pool\n"
        "use_compilation_cache()\n"
        "with worker_pool(2, 'unused') as pool:\n"
        "    theirs = [pool.submit(current_settings).result() for _ in range(2)]\n"
        "print(json.dumps({'mine': current_settings(), 'theirs': theirs}))\n"
    )
    env = {"JAX_COMPILATION_CACHE_DIR": "", _cache.ENV: str(tmp_path / "c")}
    out = json.loads(_python(code, env).strip().splitlines()[-1])
    assert out["mine"] == _cache.settings_for(tmp_path / "c")
    assert out["theirs"] == [out["mine"]] * 2

"""Untrusted input, second round: crafted run logs, corrupt caches, grids that would collide or escape,
two writers, sizes past their bounds, unreachable targets, a diverging replay, a full stdout.

Every case asserts the clear refusal (InputError naming the file, record or value; exit code 2 and one
line on stderr from the command line) and that nothing else was touched.
"""

import contextlib
import json
import math
import os
import re
from pathlib import Path

import pytest
from commands import cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ikbench.config import CONFIG_SCHEMA, make_config
from ikbench.errors import InputError
from ikbench.files import exclusive
from ikbench.grading import cache_dir, cache_key, reference_optimum
from ikbench.run import evolve
from ikbench.runlog import McapLog, read_run
from ikbench.sweep import load_grid, sweep
from ikbench.validate import validate

SMALL = {"population": 12, "generations": 2, "samples": 6}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, arm) -> Path:
    out = tmp_path_factory.mktemp("run")
    return Path(evolve(make_config(SMALL, arm), out / "r", arm, figures=False)["log"])


def _crafted(src: Path, dst: Path, result=None, config=None, generation=None, model: bytes | None = None) -> Path:
    """A copy of a run log with its result, config or first generation record replaced (by a function of
    the original) and, optionally, another attached model."""
    run = read_run(src)
    log = McapLog(dst, "x" if model is not None else run.model_xml, schemas={"ikbench.RunConfig": CONFIG_SCHEMA})
    if model is not None:  # the writer attached "x": write the bytes given as the model instead
        log._writer.add_attachment(0, 0, "models/arm4dof.xml", "application/xml", model)
    for topic, messages in run.contents.messages.items():
        if run.contents.encodings[topic] != "json":
            continue
        schema = run.contents.schemas[topic]
        for i, msg in enumerate(messages):
            if topic == "/ikbench/result" and result is not None:
                msg = result(msg)
            elif topic == "/ikbench/config" and config is not None:
                msg = config(msg)
            elif topic == "/ikbench/generation" and generation is not None and i == 0:
                msg = generation(msg)
            channel = log._channel(  # the channel and its schema, as ikbench registers them
                topic, schema, "json", lambda s=schema: log._writer.register_schema(s, "jsonschema", b"{}")
            )
            log._add(channel, None, json.dumps(msg).encode())  # any JSON, NaN included, as another writer might
    log.close()
    return dst


def _rep(msg: dict, **changes) -> dict:
    return {**msg, "representation": {**msg["representation"], **changes}}


CRAFTED = {
    "result is a list": ({"result": lambda m: [1, 2]}, "/ikbench/result"),
    "result is a string": ({"result": lambda m: "x"}, "/ikbench/result"),
    "result without status": ({"result": lambda m: {k: v for k, v in m.items() if k != "status"}}, "status"),
    "result without representation": (
        {"result": lambda m: {k: v for k, v in m.items() if k != "representation"}},
        "representation",
    ),
    "bezier representation": ({"result": lambda m: _rep(m, kind="bezier")}, "kind"),
    "negative duration": ({"result": lambda m: _rep(m, duration=-1.0)}, "duration"),
    "a huge duration": ({"result": lambda m: _rep(m, duration=1e6)}, "duration"),
    "ragged samples": ({"result": lambda m: {**m, "samples": m["samples"][:3]}}, "samples"),
    "3-column samples": (
        {"result": lambda m: {**m, "samples": [{**r, "q": r["q"][:3]} for r in m["samples"]]}},
        "/ikbench/result",
    ),
    "NaN in a sample": (
        {"result": lambda m: {**m, "samples": [{**r, "q": [math.nan, 0, 0, 0]} for r in m["samples"]]}},
        "a number is nan",
    ),
    "q of 1e200": (
        {"result": lambda m: {**m, "samples": [{**r, "q": [1e200, 0, 0, 0]} for r in m["samples"]]}},
        "outside the joint limits",
    ),
    "samples = 1e9 in the config": ({"config": lambda c: {**c, "samples": 10**9}}, "samples must be in"),
    "duration = 1e6 in the config": ({"config": lambda c: {**c, "duration": 1e6}}, "duration must be in"),
    "a bad boundary in the config": ({"config": lambda c: {**c, "boundary": "sideways"}}, "boundary"),
    "samples = 'six' in the config": ({"config": lambda c: {**c, "samples": "six"}}, "samples"),
    "a generation without best_fitness": (
        {"generation": lambda g: {k: v for k, v in g.items() if k != "best_fitness"}},
        "best_fitness",
    ),
    "a model that is not UTF-8": ({"model": b"\xff\xfe<mujoco/>"}, "not UTF-8"),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_a_crafted_log_is_refused_naming_what_is_wrong(small_run, tmp_path, case):
    changes, words = CRAFTED[case]
    path = _crafted(small_run, tmp_path / "run.mcap", **changes)
    with pytest.raises(InputError, match=None) as refused:
        validate(path, tmp_path / "v", figures=False)
    assert words in str(refused.value), str(refused.value)
    assert str(path) in str(refused.value) or "UTF-8" in str(refused.value)
    assert not (tmp_path / "v" / "validation.mcap").exists()


@pytest.mark.slow
def test_the_command_line_refuses_a_crafted_log_in_one_line(small_run, tmp_path):
    path = _crafted(small_run, tmp_path / "run.mcap", result=lambda m: _rep(m, kind="bezier"))
    for command in ("validate", "plot"):
        out = cli(command, str(path))
        assert out.returncode == 2, out.stderr
        assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


BAD_ENTRIES = {
    "a list": [1, 2],
    "null": None,
    "an empty object": {},
    "an energy that is text": "abc",
    "a NaN energy": math.nan,
    "a zero energy": 0.0,
    "no baseline": "drop-baseline",
}


@pytest.mark.parametrize("case", sorted(BAD_ENTRIES))
def test_a_corrupt_reference_cache_entry_is_recomputed_and_replaced(arm, case):
    from ikbench.problem import Problem

    problem = Problem(tuple(math.radians(a) for a in (90, -30, 30, -20)), (1.0, 1.0, 2.0), 6, 1.0, "rest", "torque-rms")
    good = reference_optimum(arm, problem, starts=2)
    path = cache_dir() / f"{cache_key(problem, arm, 2, 0)}.json"
    entry = {k: v for k, v in good.items() if k != "cached"}
    bad = BAD_ENTRIES[case]
    if bad == "drop-baseline":
        entry.pop("baseline")
    elif isinstance(bad, float) or (isinstance(bad, str) and bad == "abc"):
        entry["energy"] = bad
    else:
        entry = bad
    path.write_text(json.dumps(entry))
    again = reference_optimum(arm, problem, starts=2)
    assert again["cached"] is False and again["energy"] == good["energy"]
    assert reference_optimum(arm, problem, starts=2)["cached"] is True  # rewritten, whole


def _grid(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", ["x/../../victim", "a/b", "..", ".hidden", "a\\b", "x" * 65])
def test_a_variant_name_that_is_not_a_name_is_refused(arm, tmp_path, name):
    text = f'[variants."{name}"]\nalgorithm = "cga"\n[run]\nseeds = [1]\n'
    with pytest.raises(InputError, match="variant name"):
        load_grid(str(_grid(tmp_path, text.replace("\\", "\\\\"))), arm)


def test_cells_that_would_share_a_folder_are_refused(arm, tmp_path):
    text = "[axes]\ntarget = [[1, 1, 2], [1, 1, 2.0000001]]\n[run]\nseeds = [1]\n"
    with pytest.raises(InputError, match="would share the run folder"):
        load_grid(str(_grid(tmp_path, text)), arm)


@pytest.mark.slow  # a few seconds
def test_a_second_sweep_into_a_folder_in_use_is_refused_and_touches_nothing(arm, tmp_path):
    grid = load_grid(str(_grid(tmp_path, "[base]\npopulation = 8\ngenerations = 1\nsamples = 6\n[run]\nseeds = [1]\n")))
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with exclusive(out, "another sweep"), pytest.raises(InputError, match="in use by another sweep"):
        sweep(grid, out, workers=1)
    assert sorted(p.name for p in out.iterdir()) == [".ikbench.lock", "keep.txt"]
    assert sweep(grid, out, workers=1)["runs"] == 1  # free again once the holder is done


@pytest.mark.parametrize(
    ("settings", "words"),
    [
        ({"duration": 1e-320}, "duration must be in"),
        ({"duration": 1e4}, "duration must be in"),
        ({"samples": 100_000}, "samples must be in"),
        ({"population": 10**7}, "population must be <="),
        ({"generations": 10**9}, "generations must be <="),
        ({"algorithm": "poly", "coefficients": 400}, "coefficients must be <="),
        ({"algorithm": "poly", "sigma_mut": 1e200}, "sigma_mut must be <="),
        ({"sigma_error": 1e-200}, "sigma_error must be in"),
        ({"starts": 10**8}, "starts must be at most"),
        ({"reach": "exact", "target": [0.1, 0.1, 0.1]}, "cannot be reached exactly"),
        ({"algorithm": "optimize", "target": [0.0, 0.0, 0.0]}, "cannot be reached exactly"),
    ],
)
def test_sizes_past_their_bounds_and_unreachable_targets_are_refused_before_any_work(arm, settings, words):
    with pytest.raises(InputError, match=words.replace("(", r"\(")):
        make_config(settings, arm)


def test_too_many_workers_are_refused(arm):
    from ikbench.workers import worker_count

    with pytest.raises(InputError, match="--workers must be at most"):
        worker_count(10_000)
    assert worker_count(2, tasks=1) == 1  # a sweep of one run forks one worker


def test_a_replay_whose_simulation_diverges_fails(small_run, tmp_path):
    summary = validate(small_run, tmp_path / "v", kp=1e6, figures=False)
    assert summary["passed"] is False and "diverged" in summary["failure"]
    assert math.isfinite(summary["tracking_rms_deg"])


def test_json_output_is_strict_json():
    from ikbench.console import one_json as _json

    assert json.loads(_json({"a": math.nan, "b": [math.inf, 1.0]})) == {"a": None, "b": [None, 1.0]}


@pytest.mark.slow
def test_a_full_stdout_is_one_line_and_exit_2(tmp_path):
    with open("/dev/full", "w") as full:
        import subprocess

        from commands import COMMAND

        options = [x for k, v in SMALL.items() for x in (f"--{k}", str(v))]
        out = subprocess.run(
            [*COMMAND, "evolve", *options, "--out", str(tmp_path), "--json"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
        )
    assert out.returncode == 2 and "no space left" in out.stderr and "Traceback" not in out.stderr
    assert read_run(tmp_path / "run.mcap").status == "completed"  # the run's own files are complete


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("base = [1, 2]\n", "[base] must be a table"),
        ("base = 3\n", "[base] must be a table"),
        ("run = 3\n", "[run] must be a table"),
        ('axes = "lambda"\n', "[axes] must be a table"),
    ],
)
def test_grid_tables_of_the_wrong_type_are_refused(arm, tmp_path, text, words):
    with pytest.raises(InputError, match=words.replace("[", r"\[").replace("]", r"\]")):
        load_grid(str(_grid(tmp_path, text)), arm)


def test_a_grid_too_large_is_refused_before_its_cells_are_built(arm, tmp_path):
    values = ", ".join(str(0.0001 * (i + 1)) for i in range(1000))
    with pytest.raises(InputError, match="1000000 runs"):
        load_grid(str(_grid(tmp_path, f"[axes]\nlambda = [{values}]\npmc = [{values}]\n")), arm)


@pytest.mark.parametrize("path", ["/dev/zero", "/dev/null"])
def test_a_device_is_not_a_settings_file_or_a_grid_or_a_log(arm, path):
    from ikbench.config import read_toml

    with pytest.raises(InputError, match="not a regular file"):
        read_toml(path)
    with pytest.raises(InputError, match="not a regular file"):
        load_grid(path, arm)
    with pytest.raises(InputError, match="not a regular file"):
        validate(path)


def test_a_binary_grid_is_refused(arm, tmp_path):
    path = tmp_path / "g.toml"
    path.write_bytes(b"\x00\xff\xfe binary")
    with pytest.raises(InputError, match="not UTF-8"):
        load_grid(str(path), arm)


@pytest.mark.parametrize("address", ["foo", "", "[::1", "host:8786/extra", "tcp://"])
def test_a_scheduler_address_that_is_not_one_is_refused(arm, tmp_path, address):
    grid = load_grid(str(_grid(tmp_path, "[base]\npopulation = 8\ngenerations = 1\nsamples = 6\n")), arm)
    with pytest.raises(InputError, match="not a Dask scheduler address"):
        sweep(grid, tmp_path / "out", scheduler=address)


def test_the_memory_check_honours_the_process_limit():
    import resource

    from ikbench.config import available_memory

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, hard))
    try:
        assert available_memory() <= 4 << 30
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@pytest.mark.slow
def test_a_bad_mujoco_gl_is_one_line_where_it_matters(arm, tmp_path):
    """MUJOCO_GL picks the renderer: a render with a bogus one is refused in one line; a command that
    renders nothing loads no OpenGL backend and runs."""
    import os
    import subprocess

    from commands import COMMAND

    env = {**os.environ, "MUJOCO_GL": "bogus"}
    log = evolve(make_config(SMALL, arm), tmp_path / "r", arm, figures=False)["log"]
    render = [*COMMAND, "validate", log, "--render", str(tmp_path / "m.gif"), "--out", str(tmp_path / "v")]
    out = subprocess.run(render, capture_output=True, text=True, env=env)
    assert out.returncode == 2 and "MUJOCO_GL='bogus'" in out.stderr and "Traceback" not in out.stderr
    small = [f"--{k}={v}" for k, v in SMALL.items()]
    ran = subprocess.run([*COMMAND, "evolve", *small, "--out", str(tmp_path / "e")], capture_output=True, env=env)
    assert ran.returncode == 0, ran.stderr


def test_a_chunk_that_would_expand_past_memory_is_refused_unread(tmp_path):
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "bomb.mcap"
    with path.open("wb") as f:
        writer = Writer(f, chunk_size=200 * 2**20, compression=CompressionType.ZSTD)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/ikbench/config", "json", schema)
        writer.add_message(channel, 0, b" " * (100 * 2**20), 0)  # 100 MiB of blanks: a few kB compressed
        writer.finish()
    assert path.stat().st_size < 2**20
    with pytest.raises(InputError, match="chunk of 100 MiB"):
        read_run(path)
    with pytest.raises(InputError, match="chunk of 100 MiB"):  # cut off too: the record-by-record scan
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(path.read_bytes()[:-64])
        read_run(cut)


JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(0, 3), max_size=3),
    st.just({}),
)


def _paths(value, prefix=()):
    """Every place in a JSON value: key paths to its objects' fields and its lists' items."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value[:3]):
            yield from _paths(v, (*prefix, i))


def _put(value, path, new):
    if not path:
        return new
    head, rest = path[0], path[1:]
    if isinstance(value, dict):
        return {**value, head: _put(value[head], rest, new)}
    copy = list(value)
    copy[head] = _put(copy[head], rest, new)
    return copy


@pytest.mark.parametrize(
    ("where", "value", "named"),
    [
        (("samples", 0, "qd", 0), 7.4e76, "samples[0]/qd"),  # the fuzzer's find: torques past any float
        (("samples", 3, "qdd", 1), 1e300, "samples[3]/qdd"),
        (("samples", 2, "t"), 7e76, "samples[2]/t"),  # a log time past MCAP's 64 bits
        (("samples", 5, "t"), -3.0, "samples[5]/t"),
    ],
)
def test_logged_samples_beyond_any_plan_are_refused_by_name(small_run, tmp_path, where, value, named):
    """A result's samples with a velocity, an acceleration or a time no plan has: validate refuses the file in one
    line naming the field (it crashed writing the non-finite torques, or the time, to its log), and writes nothing."""
    crafted = _put(read_run(small_run).result, where, value)
    path = _crafted(small_run, tmp_path / "run.mcap", result=lambda _: crafted)
    with pytest.raises(InputError, match=re.escape(named)):
        validate(path, tmp_path / "v", figures=False)
    assert not (tmp_path / "v").exists() or not any((tmp_path / "v").iterdir())


def test_an_attached_model_whose_torques_pass_any_number_is_refused(small_run, tmp_path):
    """A log whose attached model has masses of 1e300 kg: its inverse dynamics are not numbers, and validate
    refuses the file in one line (it would crash writing them)."""
    xml = re.sub(r'mass="[^"]*"', 'mass="1e300"', read_run(small_run).model_xml)
    path = _crafted(small_run, tmp_path / "run.mcap", model=xml.encode())
    with pytest.raises(InputError, match="beyond any number"):
        validate(path, tmp_path / "v", figures=False)


@pytest.mark.slow
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_results_and_configs_are_validated_or_refused_never_a_crash(small_run, tmp_path_factory, data):
    """A fuzzer over the logged messages: any field of the result or the config replaced by any JSON value
    (or removed); validate either checks the file or refuses it with an InputError, nothing else."""
    run = read_run(small_run)
    topic = data.draw(st.sampled_from(["result", "config"]))
    original = run.result if topic == "result" else run.config
    where = data.draw(st.sampled_from([p for p in _paths(original) if p]))
    if data.draw(st.booleans()) and isinstance(where[-1], str):
        parent = where[:-1]
        inner = original
        for step in parent:
            inner = inner[step]
        crafted = _put(original, parent, {k: v for k, v in inner.items() if k != where[-1]})
    else:
        crafted = _put(original, where, data.draw(JUNK))
    out = tmp_path_factory.mktemp("fuzz")
    path = _crafted(small_run, out / "run.mcap", **{topic: lambda _: crafted})
    with contextlib.suppress(InputError):  # refused in one clear line is an answer too
        validate(path, out / "v", figures=False)


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MB file system (tmpfs), where the machine lets us mount one; unmounted after."""
    import subprocess

    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount)], capture_output=True)
    if made.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root and the mount capability)")
    yield mount
    subprocess.run(["umount", str(mount)], check=False)


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_keeps_what_is_complete(small_disk):
    first = cli("evolve", *[x for k, v in SMALL.items() for x in (f"--{k}", str(v))], "--out", str(small_disk / "a"))
    assert first.returncode == 0, first.stderr
    kept = {p.name: p.read_bytes() for p in (small_disk / "a").iterdir()}
    filler = small_disk / "filler"
    # fill the disk, then free 150 kB of it (unbuffered: closing the file has nothing left to write)
    with filler.open("wb", buffering=0) as f, contextlib.suppress(OSError):
        while True:
            f.write(b"\0" * 65536)
    os.truncate(filler, filler.stat().st_size - 150_000)
    out = cli("evolve", "--generations", "400", "--out", str(small_disk / "b"))
    assert out.returncode == 2, out.stderr
    assert "no space left on the device" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in (small_disk / "a").iterdir()} == kept  # nothing complete was lost
    partial = read_run(small_disk / "b" / "run.mcap")  # what did land is readable, and says so
    assert partial.status in ("truncated", "completed", "interrupted")


def test_the_config_and_start_are_on_disk_before_the_search(arm, tmp_path):
    """A run killed as its search begins leaves a log that says what it was (the first chunk is flushed)."""
    from ikbench.runwriter import open_run_log

    cfg = make_config(SMALL, arm)
    with open_run_log(tmp_path / "run.mcap", arm, cfg, None):
        as_a_crash_leaves_it = read_run(tmp_path / "run.mcap")
        assert as_a_crash_leaves_it.contents.truncated
        assert as_a_crash_leaves_it.config == json.loads(json.dumps(cfg.to_dict()))
        assert "run started" in as_a_crash_leaves_it.contents.messages["/log"][0].message


def test_a_stop_after_the_search_skips_the_grading(arm, tmp_path):
    """Ctrl-C while the reference optimum is searched: the run closes ungraded, saying so, nothing cached."""
    asked = []

    def stop() -> bool:  # no during the search's generations, yes once it has ended
        asked.append(1)
        return len(asked) > SMALL["generations"] + 1

    cfg = make_config({**SMALL, "target": [1.1, 0.9, 1.9]}, arm)  # a problem no other test grades
    summary = evolve(cfg, tmp_path / "r", arm, figures=False, reference=True, should_stop=stop)
    assert summary["status"] == "completed" and "reference" not in summary
    events = [m.message for m in read_run(summary["log"]).contents.messages["/log"]]
    assert any("not graded" in e for e in events)
    assert not (cache_dir() / f"{cache_key(cfg.problem, arm, cfg.starts, 0)}.json").exists()  # nothing half-done kept


def _nap(seconds: float) -> float:
    import time

    time.sleep(seconds)
    return seconds


def test_after_a_stop_no_queued_job_starts():
    """Two workers, ten jobs: once a stop is asked, the jobs queued in the pool are cancelled, not run."""
    from ikbench.workers import schedule

    results, stopped = schedule([0.3] * 10, _nap, _nap, lambda j, r: [], should_stop=lambda: True, workers=2)
    assert stopped
    assert sum(r is not None for r in results) <= 2  # at most the two that had started

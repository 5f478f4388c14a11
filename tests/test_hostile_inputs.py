"""Hostile inputs, third round (issue 35): TOML that nests or dots past reason, gains JSON cannot hold, work
settings checked before the work. Each a one-line InputError naming the value, quickly."""

import pytest

from ikbench.config import read_toml
from ikbench.errors import InputError
from ikbench.files import MAX_TOML_DEPTH, MAX_TOML_KEY_DOTS, parse_toml, write_atomic
from ikbench.suite.optima import verify
from ikbench.sweep.grid import load_grid
from ikbench.validate import validate

NESTED = {
    "array": "population = " + "[" * 600 + "]" * 600,  # tomllib's recursion ends in RecursionError
    "inline table": "population = " + "{a = " * 300 + "1" + "}" * 300,
}
DOTTED = {
    "bare": ".".join(["a"] * 20_000) + " = 1",  # tomllib takes seconds (its cost is the square)
    "quoted": '"a".' * 5_000 + "b = 1",
    "digits": ".".join(["1"] * 5_000) + " = 1",
}


CASES = {
    **{f"nested {k}": (v, f"nested [0-9]+ deep; at most {MAX_TOML_DEPTH}") for k, v in NESTED.items()},
    **{f"dotted {k}": (v, f"dots in all; at most {MAX_TOML_KEY_DOTS}") for k, v in DOTTED.items()},
}


@pytest.mark.parametrize(("text", "message"), CASES.values(), ids=CASES)
def test_deep_nesting_and_long_dotted_keys_are_refused_before_tomllib_in_a_config_and_a_grid(tmp_path, text, message):
    path = tmp_path / "hostile.toml"
    path.write_text(text)
    for read in (read_toml, load_grid):
        with pytest.raises(InputError, match=message):
            read(str(path))


def test_numbers_dates_strings_and_comments_are_not_dotted_keys():
    text = (
        'a.b = 1.5\nc = [2.25, 3.5e-3, {d.e = 4.0}]\nf = "x.y.z" # g.h.i\n'
        "t = 1979-05-27T07:32:00.999\nu = '''v.w\n.x'''\n[tab.le]\nk = 0.0\n"
    )
    assert parse_toml(text, "t")["a"]["b"] == 1.5  # parsed: 3 key dots, nesting 2


@pytest.mark.parametrize("gain", ["kp", "kd"])
@pytest.mark.parametrize("value", [1e308, 1e10, -1.0, float("nan")])
def test_a_gain_past_the_bound_is_refused_before_the_replay(tmp_path, gain, value):
    with pytest.raises(InputError, match=rf"{gain} must be a number in \[0, 1e\+09\]"):
        validate(tmp_path / "none.mcap", tmp_path / "v", **{gain: value}, figures=False)
    assert not (tmp_path / "v").exists()


@pytest.mark.parametrize("workers", [0, 100_000])
def test_verify_checks_its_workers_before_any_search(workers):
    with pytest.raises(InputError, match="--workers must be"):
        verify(ids=["ikb-phys-1/00"], workers=workers)


def test_an_atomic_write_never_replaces_a_link(tmp_path):
    target = tmp_path / "target.txt"
    target.write_text("mine")
    (tmp_path / "out.md").symlink_to(target)
    with pytest.raises(InputError, match=r"out\.md is a symbolic link"):
        write_atomic(tmp_path / "out.md", "theirs")
    assert target.read_text() == "mine" and (tmp_path / "out.md").is_symlink()

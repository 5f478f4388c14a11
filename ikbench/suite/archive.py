"""Archives of published runs to compare against without re-running them (COCO's archives are the model):
the anytime data of every run of a suite experiment, compact, shipped with the package.

``ikbench suite report DIR --against leaderboard`` draws and tabulates a user's algorithms beside the
archive's (named ``cma-ipop (leaderboard)``), from :func:`load_archive`. An archive is written from a
suite run's folder by :func:`write_archive`: per run its algorithm, formulation, instance, seed, budget,
evaluations and trace (evaluation numbers and torque RMS to 7 significant digits), gzip-compressed JSON.
"""

from __future__ import annotations

import gzip
import json
from importlib import resources
from pathlib import Path

from ikbench.errors import InputError

ARCHIVES = {"leaderboard": "archive-leaderboard.json.gz"}  # name -> file in ikbench/data
_FIELDS = ("algorithm", "formulation", "instance", "seed", "budget", "evaluations")


def archive_bytes(records: list[dict], name: str, description: str) -> bytes:
    """The archive of ``records`` (a suite run's trace records) as gzip-compressed JSON."""
    from ikbench.suite.experiment import record_formulation

    runs = []
    for r in records:
        run = {k: r[k] for k in _FIELDS if k != "formulation"}
        run["formulation"] = record_formulation(r)
        run["e"] = [int(e) for e, _ in r["trace"]]
        run["v"] = [float(f"{v:.7g}") for _, v in r["trace"]]
        runs.append(run)
    data = {"archive": name, "description": description, "runs": runs}
    return gzip.compress(json.dumps(data, separators=(",", ":")).encode(), mtime=0)


def write_archive(out_dir: str | Path, path: str | Path, name: str, description: str) -> Path:
    """The archive of every complete run under ``out_dir`` (a suite run's folder) written to ``path``."""
    from ikbench.files import write_atomic
    from ikbench.suite.experiment import read_records

    records = read_records(out_dir)
    if not records:
        raise InputError(f"{out_dir} holds no complete suite run to archive")
    return write_atomic(path, archive_bytes(records, name, description))


def load_archive(name: str) -> list[dict]:
    """The runs of archive ``name`` as trace records (their algorithm named ``<algorithm> (<name>)``, no log);
    InputError for an archive that is not shipped."""
    if name not in ARCHIVES:
        raise InputError(f"no archive {name!r}; the shipped: {', '.join(ARCHIVES)}")
    source = resources.files("ikbench") / "data" / ARCHIVES[name]
    if not source.is_file():
        raise InputError(f"archive {name!r} is not in this installation ({ARCHIVES[name]})")
    data = json.loads(gzip.decompress(source.read_bytes()))
    return [
        {
            **{k: run[k] for k in _FIELDS},
            "algorithm": f"{run['algorithm']} ({name})",
            "trace": [[e, v] for e, v in zip(run["e"], run["v"], strict=True)],
            "log": None,
            "archive": name,
        }
        for run in data["runs"]
    ]

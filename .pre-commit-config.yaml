# pre-commit install: these run on every commit, as CI runs them (.ci/run).
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.8.6
    hooks:
      - id: ruff
        args: [--fix]
      - id: ruff-format
  - repo: local
    hooks:
      - id: mypy
        name: mypy (ikbench/, config in pyproject.toml)
        entry: mypy
        language: system  # the project's own environment: pip install -e ".[dev]"
        types: [python]
        pass_filenames: false

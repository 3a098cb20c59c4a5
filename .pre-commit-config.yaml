# The checks of .ci/run, at `git commit` (after `pre-commit install`; `pre-commit run --all-files` runs
# them all now).  Local hooks only: each runs the tool of the project's own virtual environment
# (.venv, set up as the README says, with the dev extra), at the version pyproject.toml asks for;
# nothing is fetched from hook repositories.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        files: ^(src|tests|bench)/
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
        files: ^(src|tests|bench)/
      - id: mypy
        name: mypy (src, tests)
        entry: .venv/bin/mypy src tests
        language: system
        types_or: [python, pyi]
        files: ^(src|tests)/
        pass_filenames: false
      - id: lint-imports
        name: import contracts (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        types_or: [python, pyi]
        files: ^src/
        pass_filenames: false

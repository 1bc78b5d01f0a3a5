# pre-commit hooks: the lint step of .ci/run on the files of each commit.
#   pip install pre-commit && pre-commit install
# Local hooks (language: system) run the ruff of your environment, the version that constraints.txt
# pins and scripts/setup.sh installs (the dev extra), so they need no network and cannot drift from
# CI's ruff. The settings are pyproject.toml's [tool.ruff]. `ruff format` rewrites the files it
# would change and the commit then stops: `git add` them and commit again.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]

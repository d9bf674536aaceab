# For those who use pre-commit (pip install pre-commit && pre-commit install): the same ruff,
# lint and format, that .ci/run runs before the tests, on the files of each commit.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8
    hooks:
      - id: ruff-check
      - id: ruff-format

# pre-commit install   # then every commit runs these on the files it changes
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy (strict on common/)
        entry: mypy
        language: system
        pass_filenames: false
        files: ^common/

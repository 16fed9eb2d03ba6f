site_name: wbcvfi
site_description: Whole-body control with vector field inequalities and dual-quaternion dynamics, on Pinocchio
docs_dir: docs
strict: true
exclude_docs: |
  _hooks/
hooks:
  - docs/_hooks/schema_page.py
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Install: install.md
  - Python API tutorial: tutorial.md
  - Writing an experiment: experiments-writing.md
  - Schema reference: schema.md
  - Bringing your own robot: robots.md
  - The experiments: experiments.md
  - Dynamics reports: dynamics.md
  - Command line: cli.md
  - Performance: PERFORMANCE.md
  - API reference:
      - reference/index.md
      - reference/engine.md
      - reference/robots.md
      - reference/kinematics.md
      - reference/dq.md
      - reference/vfi.md
      - reference/control.md
      - reference/dynamics.md
      - reference/sim.md
      - reference/runner.md
      - reference/benchmarks.md
      - reference/errors.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false  # 'a, b: ...' entries documenting two parameters at once
              warn_missing_types: false   # types are in the signatures
            show_source: false
            show_root_heading: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]

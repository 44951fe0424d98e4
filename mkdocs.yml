site_name: ehaarm
site_description: >-
  Simulate, control, train and tune a two-joint robot arm driven by electro-hydraulic
  actuators (neural adaptive backstepping with prescribed performance), in JAX.
docs_dir: docs
site_dir: site
strict: true
# docs/hooks/ holds the build's hook, not pages
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/notebooks.py
watch:
  - src
  - notebooks

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Switch to dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Switch to light mode

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  # the notebooks (notebooks/*.py, jupytext percent files, added by docs/hooks/notebooks.py),
  # rendered as they are: never executed by the build, no cache folder written
  - mkdocs-jupyter:
      include: ["notebooks/*.py"]
      execute: false
      cache: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              # Some parameters are deliberately unannotated (callables, array-likes, diffrax
              # objects); their docstrings describe them.
              warn_missing_types: false
            show_source: false
            members_order: source
            filters: ["!^_"]
            show_root_heading: true
            merge_init_into_class: true
            show_signature_annotations: true

nav:
  - Home: index.md
  - The model: model.md
  - File formats: formats.md
  - Robustness analysis: robustness.md
  - Performance: performance.md
  - Reproduction report: reproduction.md
  - Readings study: readings.md
  - Notebooks:
      - Robustness sweep: notebooks/robustness_sweep.py
      - Gain tuning: notebooks/gain_tuning.py
  - API reference:
      - Model: api/model.md
      - Control: api/control.md
      - Simulation: api/simulation.md
      - Files and figures: api/files.md
      - Pretraining: api/pretraining.md
      - Sweep: api/sweep.md
      - Tuning: api/tuning.md
      - Errors: api/errors.md

site_name: fxt-jax
site_description: >-
  Adaptive fuzzy fixed-time control of strict-feedback systems with mismatched disturbances,
  as a pure, jitted, differentiable JAX closed loop with Monte-Carlo checks and a gradient tuner.
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            members_order: source
            heading_level: 2
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Getting started: index.md
  - Using fxt-jax:
      - Tuning: tuning.md
      - Monte-Carlo: montecarlo.md
      - Scenarios: scenarios.md
      - "A rig's realities": rig.md
      - Baseline controllers: baselines.md
      - Searching for the worst case: search.md
      - Plants: plants.md
      - Presets and parameter sets: parameters.md
      - Exporting the controller: export.md
      - The controller as an FMU: fmu.md
      - Command line: cli.md
  - Results:
      - Findings: findings.md
      - Benchmarks: benchmarks.md
  - Background:
      - Numerics: numerics.md
      - Reading the paper: paper-notes.md
  - Library:
      - Library tour: library.md
      - Examples: examples.md
  - API reference:
      - Overview: api/index.md
      - model: api/model.md
      - plants: api/plants.md
      - params: api/params.md
      - sim: api/sim.md
      - analysis: api/analysis.md
      - search: api/search.md
      - report: api/report.md
      - export: api/export.md
      - io: api/io.md
      - tuning: api/tuning.md
  - Changelog: changelog.md

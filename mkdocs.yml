site_name: bsrtrack
site_description: Trajectory-tracking control of a biomimetic spherical underwater robot (ADRC, after the paper "Trajectory Tracking Control for a Biomimetic Spherical Robot Based on ADRC")
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - tools/mkdocs_hooks.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Scenarios: scenarios.md
      - Reproducing Section IV: reproduce.md
      - Comparing controllers: comparing.md
      - The compare command: compare-command.md
      - Comparison method and results: compare.md
      - ADRC+ in brief: adrc-plus-overview.md
      - ADRC+ in depth: adrc-plus.md
      - Sweeps and tuning: sweeps-and-tuning.md
      - Gymnasium, python-control, analysis: interop.md
      - Reinforcement learning: rl.md
      - On the robot: robot.md
      - Deployment details: deploy.md
      - Foxglove: foxglove.md
      - Ground stations: ground-stations.md
      - Soak test: soak.md
      - Identifying a robot: identify.md
      - Missions: missions.md
  - Reference:
      - Scenario keys: reference/scenario.md
      - Python API: reference/api.md
      - Python API guide: python-api.md
      - Results files: results-files.md
  - Paper notes: paper-notes.md
  - Analysis notes: analysis-notes.md
  - Architecture: architecture.md
  - Performance: performance.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md

site_name: fdd-bench
site_description: "Fault detection and diagnosis on realistic plants: Gymnasium envs with injected faults, diagnosers, and a held-out benchmark suite"
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    primary: indigo
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details
hooks:
  - mkdocs_hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            show_source: false
            docstring_style: google
            show_root_heading: true
            heading_level: 2
            members_order: source
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Envs:
      - envs/index.md
      - SeriesPlant: envs/seriesplant.md
      - AMB: envs/amb.md
      - IntruderWall: envs/intruderwall.md
  - Diagnosers:
      - diagnosers/index.md
      - Write your own: diagnosers/custom.md
      - Fault model bank: diagnosers/bank.md
      - Pattern recognition: diagnosers/pattern.md
      - CUSUM: diagnosers/cusum.md
      - Reinforcement learning: diagnosers/rl.md
      - Intruder-game agent: diagnosers/intruder.md
  - Scoring and the suite:
      - guide/scoring.md
      - The held-out suite: guide/suite.md
      - Reading a score card: guide/scorecard.md
      - Sweeps and reports: guide/sweeps.md
  - CLI reference: cli.md
  - Results:
      - results/index.md
      - The suite: results/suite.md
      - The dissertation's tables: results/dissertation.md
      - Speed: results/speed.md
  - Architecture and contracts: architecture.md
  - Trust and security: security.md
  - Development: development.md
  - API:
      - api/envs.md
      - api/agents.md
      - api/benchmarks.md

site_name: dppt
site_description: >-
  Deep Predictive Policy Training using Reinforcement Learning (Ghadirzadeh et al., IROS 2017),
  reproduced in MuJoCo on a CPU
docs_dir: docs
site_dir: site
# plain .html pages, so site/index.html reads from the file system without a server
use_directory_urls: false
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode
extra_css:
  - stylesheets/extra.css
markdown_extensions:
  - tables
  - def_list
  - attr_list
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
# the committed results/ and reports/ served beside the pages (their ../results/ links)
hooks:
  - docs/hooks/results.py
exclude_docs: |
  /hooks/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
not_in_nav: |
  /results/
  /reports/
nav:
  - Home: index.md
  - Commands, outputs and ablations: usage.md
  - Layers:
      - Simulated PR2, worlds and tasks: sim.md
      - "Behaviour g_b": behavior.md
      - "Perception f_p": perception.md
  - Stages:
      - "Reaching: Table I": reaching.md
      - "Robot tasks: Table II": robot-tasks.md
      - Regime map: regimes.md
      - Model draws: draws.md
      - Behaviour-model study: behavior-study.md
  - Replication and verify: replication.md
  - The setup the paper leaves unstated: unstated.md
  - Benchmarks: benchmarks.md
  - Reference:
      - Glossary: glossary.md
      - Library API: api.md
      - Design notes: design.md
      - Decisions and tuning history: decisions.md
  - Changelog: changelog.md

site_name: swarm-search
site_description: Intermittent information-driven search with drones — the Ristic & Skvortsov searcher, swarms in PettingZoo, drones over Zenoh
repo_url: https://github.com/swarm-search/swarm-search
edit_uri: ""
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.suggest

# The data the commands wrote (their reports are rendered into results/ by docs/gen_pages.py, beside the command
# that made them) and the generator itself are not pages of their own.
exclude_docs: |
  gen_pages.py
  /reproduction/*.md
  /fusion_tail/*.md
  /phase_study/**/*.md
  /scaling*/*.md
  /study/*.md
  /team_study*/*.md
  *.txt

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py
  - literate-nav:
      nav_file: SUMMARY.md
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

nav:
  - Home: index.md
  - Tutorials:
      - Reproduce the paper: tutorials/reproduce.md
      - Multi-drone experiments: tutorials/experiments.md
      - Drones as processes: tutorials/processes.md
  - The model: model.md
  - The swarm: swarm.md
  - Learning agents: learning.md
  - Keys, threats and faults: security.md
  - The wire: wire.md
  - Performance: performance.md
  - Design: design.md
  - Layout and conventions: layout.md
  - Results: results/
  - Reference:
      - CLI: reference/cli.md
      - API: reference/api/
  - Changelog: changelog.md
  - Contributing: contributing.md
  - License: license.md

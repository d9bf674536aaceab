site_name: planetsim
site_description: A planetary-impact simulator, SPH and Barnes-Hut gravity in Taichi kernels, recorded with Rerun
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks.py
  figures.py
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Overview: index.md
  - Getting started: getting-started.md
  - Using planetsim:
      - Scene keys: scenes.md
      - Outputs and file formats: outputs.md
      - Materials and planets: planets.md
      - Run folders, faults and resume: runs.md
      - Campaigns: campaigns.md
      - Many processes: parallel.md
      - Backends: backends.md
      - Python API: api.md
      - Teaching: teaching.md
  - Methods and evidence:
      - Methods: methods.md
      - Verification: verification.md
      - Error against run time: report.md
      - Performance: performance.md
      - Measurements: results.md
  - For developers:
      - Code layout: layout.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_root_heading: true
            show_source: false
            heading_level: 4
            members_order: source
            docstring_style: google
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

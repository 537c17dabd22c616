site_name: Legible
site_description: Train legible robot motion planners and run the human study that measures them.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Installing: install.md
  - Results: results.md
  - Methods: methods.md
  - Clips: clips.md
  - Running a study: study.md
  - Analysis: analysis.md
  - Command line: cli.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - Contributing: contributing.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - mkdocs-click
hooks:
  - tools/mkdocs_hooks.py

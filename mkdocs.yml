site_name: fruitloc
site_description: Apple localization for picking robots from a calibrated stereo camera
docs_dir: docs
# Build from the repository root (`mkdocs build --strict`): the results pages include
# bench/results/*.md through pymdownx.snippets, whose base_path is the current folder.
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Overview: index.md
  - Your own camera: guide.md
  - How it works: how-it-works.md
  - Segmentation: segmentation.md
  - Apple pose (RGB-D, stereo): pose.md
  - Service (fruitloc serve): service.md
  - Picking in simulation: simulation.md
  - Model cards: model-cards.md
  - Results: results.md
  - Datasets: datasets.md
  - Tuning: tuning.md
  - Development: development.md
  - Data and licences: licences.md
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/bench_results.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

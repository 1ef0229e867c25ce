site_name: jaxdem
site_description: A JAX-native, differentiable discrete element method (DEM) simulator for granular matter
docs_dir: docs
strict: true
exclude_docs: |
  _hooks/
  figures/*.csv

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/weather-night, name: dark mode}
    - scheme: slate
      toggle: {icon: material/weather-sunny, name: light mode}

hooks:
  - docs/_hooks/notebook.py
  - docs/_hooks/sphinx_roles.py

plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include: ["*.ipynb"]
      cache: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - Units: concepts/units.md
      - Contact laws: concepts/contact-laws.md
      - The chamber and its frame: concepts/chamber.md
      - Masking and exits: concepts/exits.md
      - Flow rates and their errors: concepts/flow-rates.md
      - Modelling choices: concepts/modelling-choices.md
      - Rigid clumps: concepts/clumps.md
      - Design: concepts/design.md
  - Scene files: scene-files.md
  - How-to:
      - Sweeps: howto/sweeps.md
      - The critical frequency: howto/critical.md
      - Mixtures: howto/mixtures.md
      - Designing the sorter: howto/design.md
      - The zigzag chain: howto/zigzag.md
      - Trajectories in OVITO and ParaView: howto/trajectories.md
      - Resume and --from: howto/resume.md
      - GPUs and clusters: howto/gpus-clusters.md
  - Notebook: experiments/explore.ipynb
  - Validation: validation.md
  - Results:
      - Against the thesis: results/thesis.md
      - Critical frequency: results/critical.md
      - Mixtures and the zigzag chain: results/mixtures.md
      - Grain shape: results/shape.md
      - Designing the sorter: results/design.md
      - Time step and precision: results/time-step.md
  - Benchmarks: benchmarks.md
  - API reference:
      - jaxdem: api/index.md
      - engine: api/engine.md
      - scene: api/scene.md
      - observe: api/observe.md
      - output: api/output.md
      - studies: api/studies.md
      - verify: api/verify.md
  - Changelog: changelog.md

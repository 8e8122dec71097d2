site_name: igen
site_description: Design, simulate, size, tune and drive hand-held inertia generators (3-DOF rotational)
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
exclude_docs: |
  *.py
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - mkdocs-click
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Tutorials:
      - tutorials/index.md
      - "Fig. 3: simulate": tutorials/fig3.md
      - "Fig. 4: sweep": tutorials/fig4.md
      - "Tuning the loops": tutorials/tuning.md
      - "The bench": tutorials/bench.md
  - How-to guides:
      - Write a concept plugin: how-to/plugin.md
      - Connect the real bench: how-to/real-bench.md
      - The IMU firmware: how-to/firmware.md
      - Validate and identify: how-to/validate.md
      - Render real hand motions: real-motions.md
      - Performance and first run: performance.md
  - Commands in depth:
      - igen simulate: guide/simulate.md
      - igen devices, plugins: guide/devices.md
      - igen sweep: guide/sweep.md
      - igen tune: guide/tune.md
      - igen run: guide/run.md
  - Reference:
      - CLI (from --help): reference/cli.md
      - Exit codes: reference/exit-codes.md
      - Files (generated): reference/files.md
      - Device files: reference/files-guide.md
      - Outputs (generated): reference/outputs.md
      - Outputs and JSON keys: reference/outputs-guide.md
      - Limits and hostile input: reference/limits.md
      - Python API: reference/api.md
  - Explanation:
      - The physics (eq. 1-8): explanation/physics.md
      - Estimation and control: explanation/estimation.md
      - The verdict: explanation/verdict.md
      - Architecture (rings): architecture.md
      - Design decisions: explanation/design.md
  - Development:
      - Tests and benchmarks: development/tests.md

# The manual: `pip install ".[docs]" && mkdocs build --strict` (or `mkdocs serve`); .ci/run builds it, and
# --strict fails on a broken link, a link to a missing page or anchor, and a docstring the reference cannot render.
site_name: rh-ddp
site_description: Robust Hybrid DDP for legged robots through uncertain impacts
docs_dir: docs
strict: true

theme:
  name: material
  font: false            # no web fonts: the built manual reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            separate_signature: true
            merge_init_into_class: true

nav:
  - Home: index.md
  - Install: install.md
  - The paper's examples:
      - The double integrator: double-integrator.md
      - The two-link walker: walker.md
  - Robots and configs:
      - Your own robot: robots.md
      - Config files: config.md
      - A robot zoo: zoo.md
      - Gaits: gaits.md
      - Within the robot's limits: limits.md
      - A policy that adapts to the impact: adaptive-policy.md
      - The plans in MuJoCo: mujoco.md
      - Meshcat and rh-ddp show: visualisation.md
  - Tools:
      - The command line: cli.md
      - Batch planning: batch.md
  - Inside:
      - How the solver works: solver.md
      - Extending rh-ddp: extending.md
      - Design notes: design.md
      - "Design notes: executable plans": design-executable-plans.md
      - "Design notes: uncertain ground height": design-terrain.md
      - Performance: performance.md
      - Testing: testing.md
      - "Testing: the mutation run": testing-mutation.md
  - API reference:
      - api/index.md
      - rh_ddp: api/rh_ddp.md
      - rh_ddp.legged: api/legged.md
      - rh_ddp.config: api/config.md
      - rh_ddp.io: api/io.md
      - rh_ddp.numdiff: api/numdiff.md
      - rh_ddp.viz.meshcat: api/meshcat.md

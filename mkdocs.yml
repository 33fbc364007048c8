# The vqloco documentation site: `mkdocs serve` to read it locally, `mkdocs build --strict` (what .ci/run
# runs) to check it; any warning, e.g. a broken link or an API reference that does not resolve, fails.
site_name: vqloco
site_description: Highly dynamic quadruped behaviours from dog motion capture, in batched MuJoCo MJX
docs_dir: docs
site_dir: site
use_directory_urls: false  # the built site opens from file:// too
exclude_docs: |
  *.py

theme:
  name: material
  font: false  # the system fonts: no font requests to the network when the site is read offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    primary: blue grey

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details
  - pymdownx.arithmatex:
      generic: true

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false  # "width, height: ..." documents several parameters at once
              warn_missing_types: false   # the types are in the signatures
            extensions:
              - docs/griffe_rst.py:RestToMarkdown
            show_submodules: true
            show_source: false
            show_root_heading: false
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            separate_signature: true
            merge_init_into_class: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - User guide:
      - Install and first run: guide/install.md
      - Commands: guide/commands.md
      - Data formats: guide/data.md
      - Your own mocap: guide/own-mocap.md
      - Training both stages: guide/training.md
      - Evaluation protocol: guide/evaluation.md
      - Pretrained skills: guide/pretrained.md
      - Play, export, deploy, sim-to-sim: guide/deploy.md
      - Rendering: guide/rendering.md
      - Scaling up: guide/scaling.md
      - Bad input and interruptions: guide/reliability.md
  - Design:
      - The method: design/method.md
      - Package map and data flow: design/packages.md
      - Robot, PD control and solver: design/robot.md
      - Observation and action specs: design/specs.md
  - Results: results.md
  - All measurements: benchmarks/RESULTS.md
  - API reference:
      - Overview: api/index.md
      - vqloco (top level): api/vqloco.md
      - vqloco.motion: api/motion.md
      - vqloco.envs: api/envs.md
      - vqloco.rewards: api/rewards.md
      - vqloco.networks: api/networks.md
      - vqloco.learning: api/learning.md
      - vqloco.training: api/training.md
      - vqloco.commands: api/commands.md
      - vqloco.analysis: api/analysis.md
      - vqloco.pretrained: api/pretrained.md
      - vqloco.export: api/export.md
      - vqloco.deploy: api/deploy.md
      - vqloco.sim2sim: api/sim2sim.md
      - vqloco.play: api/play.md
      - vqloco.validate: api/validate.md

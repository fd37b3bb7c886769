site_name: onoff-cosim
site_description: Sparse-sensing ON-OFF control (Edamana & Oldham), planned offline and co-simulated against an FMU plant
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
  highlightjs: false  # no script from a CDN: the site reads offline
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Your own plant: own-plant.md
  - Planning and its certificates: planning.md
  - Plants and FMUs: plants.md
  - Studies and the paper's numbers: studies.md
  - How the paper's numbers are read: paper-readings.md
  - The controller for the robot: controller.md
  - Troubleshooting and exit statuses: troubleshooting.md
  - Scenario reference: scenario.md
  - Python API: python-api.md
  - Benchmarks: benchmarks.md
  - Development: development.md

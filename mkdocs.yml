site_name: Aerial manipulator FTC
site_description: Fault-tolerant companion controller for aerial manipulators, with a PX4-like SITL
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
markdown_extensions:
  - tables
  - toc:
      permalink: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - User guide:
      - Install: guide/install.md
      - The companion: guide/companion.md
      - Flying a real PX4: guide/px4.md
      - Flying ArduCopter: guide/ardupilot.md
      - The SITL: guide/sitl.md
      - Campaigns: guide/campaigns.md
      - Tuning: guide/tuning.md
      - Configuration files: guide/configuration.md
  - Results:
      - Paper reproduction: results/paper.md
      - Campaigns: results/campaigns.md
      - Link table: results/link.md
      - Benchmarks: results/benchmarks.md
      - JSBSim cross-check: results/crosscheck.md
  - Design:
      - Architecture: design/architecture.md
      - Control equations: design/control.md
      - MAVLink interface: design/mavlink.md
      - The PX4-like core: design/px4_core.md
      - Conformance: design/conformance.md
      - Estimators: design/estimators.md
      - Sensing: design/sensing.md
      - The plant: design/plant.md
      - The fast engine: design/fast_engine.md
      - Frames and units: design/frames.md
      - Layout: design/layout.md
  - Research log: research-log.md

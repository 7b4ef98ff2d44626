site_name: delaytrack
site_description: Delay-compensated trajectory tracking for differential-drive robots
docs_dir: docs
site_dir: site
strict: true

# Broken links, anchors and pages left out of the nav are warnings, so
# errors under strict.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [python]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            members_order: source
            filters: ["!^_"]

nav:
  - Home: index.md
  - Architecture: architecture.md
  - Numerics: numerics.md
  - The scenario file: scenario.md
  - Design tool: design-tool.md
  - The paper:
      - paper.md
      - Full comparison table: paper/results.md
  - Deploying: deploying.md
  - Platoons: platoon.md
  - Quickstart, a Turtlebot3: quickstart-turtlebot3.md
  - Safety and security: safety.md
  - Identifying the delay: identify.md
  - Performance: performance.md
  - Python API: api.md

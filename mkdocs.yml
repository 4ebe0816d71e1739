# The user documentation: `mkdocs build --strict` (CI) fails on a broken link or a page left
# out of the navigation. The API page is generated from the docstrings (mkdocstrings).
site_name: jaxcal
site_description: Touchscreen calibration of robot arms with differentiable kinematics in JAX
docs_dir: docs
site_dir: site
strict: true
theme:
  name: readthedocs
nav:
  - Home: index.md
  - Getting started: getting_started.md
  - The procedure and its models: tour.md
  - Refinement: refinement.md
  - M4 and touches chosen online: m4_and_active.md
  - A moved screen: relocation.md
  - Fleets and many hosts: fleet.md
  - Your own arm: new_robot.md
  - The real robot: real_robot.md
  - Twin profiles: twin_profile.md
  - Benchmarks: benchmarks.md
  - Python API: api.md
  - The repository: layout.md
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
not_in_nav: |
  benchmarks/*.json
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 2

# API documentation site: `pip install -e ".[docs]" && mkdocs serve` (or `mkdocs build --strict`,
# as .ci/docs.sh does). Pages are in docs/; the API reference is generated from the docstrings
# (Google style) by mkdocstrings.
site_name: ftc_opt
site_description: >-
  Fault-tolerant control of torque-controlled redundant robot arms: the generalized
  failure-susceptibility (GFS) with exact CasADi derivatives, hierarchical QP and MPC, validated
  in MuJoCo.
docs_dir: docs
site_dir: site
exclude_docs: |
  /api/_sphinx_roles.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

# results.md, timing.md and campaigns.md (owned by the experiments) embed figures and link files
# of the repository (../results/*.png, ../ftc_opt/robots/README.md) that are not part of the
# site; those links resolve on GitHub and in the checkout. mkdocs can only set link checks for
# all pages at once, so they are reported at "info" level here, and .ci/docs.sh fails the build
# on any such report about a page other than those three (this site's own pages stay checked).
validation:
  links:
    not_found: info
    absolute_links: info
    unrecognized_links: info
    anchors: info
  nav:
    omitted_files: warn
    not_found: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings name objects with Sphinx roles (:class:`...`); render them as links
            extensions:
              - docs/api/_sphinx_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              ignore_init_summary: true
              # many Args sections describe two parameters on one line ("q, qd: ...") or
              # parameters of a factory; do not warn about those
              warn_unknown_params: false
              warn_missing_types: false
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            heading_level: 2

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Results: results.md
  - Timing: timing.md
  - Fault campaigns: campaigns.md
  - The hierarchical QP: hqp.md
  - Failure detection: detection.md
  - API reference:
      - api/index.md
      - Models and dynamics:
          - api/robot.md
          - api/state.md
          - api/symbolic.md
          - api/selection.md
      - Indices: api/indices.md
      - Controllers:
          - api/control.md
          - api/osf.md
          - api/hqp.md
          - api/qp.md
          - api/mpc.md
          - api/methods.md
          - api/detection.md
      - Simulation:
          - api/simulation.md
          - api/trajectories.md
      - Fault campaigns: api/campaign.md
      - Utilities:
          - api/atomic.md
          - api/machine.md
          - api/errors.md

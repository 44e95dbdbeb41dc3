# The docs site: `mkdocs serve` to read it, `make docs` (part of `make test`) to check that it builds strictly.
site_name: skylane
site_description: Joint transport and communication control of cellular-connected UAVs on an aerial highway.
docs_dir: docs
site_dir: .site  # `make docs` builds into a temporary folder instead
theme:
  name: mkdocs
  navigation_depth: 3

# docs/results holds every study's cells (tables, weights); the site takes each REPORT.md (and a study's GOAL.md, its
# goal cell by cell) and its figures only, which are all that a report links to. The raw speed files stay repository
# paths.
exclude_docs: |
  /results/**
  !/results/**/REPORT.md
  !/results/**/GOAL.md
  !/results/**/figures/**
not_in_nav: |
  /results/**/REPORT.md
  /results/**/GOAL.md

# What --strict turns into errors: a link to a missing page or file, a missing anchor, a nav entry without its page.
validation:
  nav:
    omitted_files: info
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

nav:
  - Home: index.md
  - Using skylane: USAGE.md
  - The model: MODEL.md
  - The study: STUDY.md
  - Speed: SPEED.md
  - API:
      - skylane: api/skylane.md
      - skylane.config: api/config.md
      - skylane.files: api/files.md
      - skylane.env: api/env.md
      - skylane.agents: api/agents.md
      - skylane.baselines: api/baselines.md
      - skylane.oracle: api/oracle.md
      - skylane.experiments: api/experiments.md
      - skylane.paper: api/paper.md
      - skylane.integrations: api/integrations.md

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_submodules: true  # a package's page follows its modules as they are added or moved
            merge_init_into_class: true
            show_signature_annotations: true
            docstring_style: google

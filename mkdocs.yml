# The manual: `python3 -m mkdocs build --strict` (in the test command) or `python3 -m mkdocs serve`.
# Its CLI reference, API reference, configuration, validation figures and design page are made
# from the code and the benches' output at build time (docs/hooks/manual.py).
site_name: acldss manual
site_description: Decision support for ACL reconstruction - the clinician's guide, the API, deployment, the model
docs_dir: docs
site_dir: build/site
dev_addr: 127.0.0.1:8002  # `mkdocs serve`; acldss serve has 8000 and 8001
exclude_docs: |
  hooks/
  generated/
hooks:
  - docs/hooks/manual.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Clinician's guide: clinician.md
  - API:
      - API guide: api.md
      - API reference: api-reference.md
  - Deployment: deployment.md
  - The model:
      - The model: model.md
      - Validation: validation.md
  - CLI reference: cli.md
  - Design: design.md
  - Changelog: changelog.md

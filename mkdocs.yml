# The probrl book: `./docs/build.sh` (MkDocs, strict: a broken link or anchor fails).
# Its pages are docs/book/; docs/results/ (the committed reports and measurements) and
# docs/clips/ are part of the site, so the book links them and the build checks them.
site_name: probrl
site_description: ARSM gradients, CARSM, IDAC and DPQ — the dissertation's methods as fast, reproducible software
docs_dir: docs
site_dir: site
use_directory_urls: false
strict: true
exclude_docs: |
  requirements.txt
  hooks.py
  build.sh
  results/**/runs/
  book/algorithms/parameters/
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.suggest
markdown_extensions:
  - admonition
  - tables
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: [docs/book]
      check_paths: true
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [python/python]
          options:
            show_source: false
            docstring_style: google
            members_order: source
            show_root_heading: true
nav:
  - Home: book/index.md
  - Getting started: book/getting-started.md
  - Concepts:
      - book/concepts/index.md
      - Reproducibility: book/concepts/reproducibility.md
  - Environments:
      - book/environments/index.md
      - Classic control: book/environments/classic-control.md
      - Box2D: book/environments/box2d.md
      - MuJoCo: book/environments/mujoco.md
  - Algorithms:
      - book/algorithms/index.md
      - REINFORCE: book/algorithms/reinforce.md
      - A2C: book/algorithms/a2c.md
      - RELAX: book/algorithms/relax.md
      - ARSM-MC and ARS-MC: book/algorithms/arsm-mc.md
      - CARSM: book/algorithms/carsm.md
      - TRPO and CARSM-TRPO: book/algorithms/trpo.md
      - PPO: book/algorithms/ppo.md
      - SAC: book/algorithms/sac.md
      - TD3: book/algorithms/td3.md
      - TQC: book/algorithms/tqc.md
      - IDAC and SDPG: book/algorithms/idac.md
      - DPQ: book/algorithms/dpq.md
      - QT-Opt: book/algorithms/qt-opt.md
  - How it is built:
      - The training core: book/design/training-core.md
      - "Ch. 2: ARSM-MC, A2C, RELAX": book/design/ch2.md
      - "Ch. 3: CARSM, TRPO": book/design/ch3.md
      - "Ch. 4: IDAC": book/design/ch4.md
      - "§5.2.1: DPQ, QT-Opt": book/design/ch5.md
  - Using a trained agent: book/using-agents.md
  - Estimators: book/estimators.md
  - Reproduced results:
      - book/reproduce/index.md
      - What reproduces: book/reproduce/findings.md
      - MNIST tables: book/reproduce/mnist.md
      - "fig2.3": book/reproduce/targets/fig2.3.md
      - "table2.1": book/reproduce/targets/table2.1.md
      - "table2.2": book/reproduce/targets/table2.2.md
      - "fig3.1": book/reproduce/targets/fig3.1.md
      - "fig3.2": book/reproduce/targets/fig3.2.md
      - "figB.2": book/reproduce/targets/figB.2.md
      - "fig3.3": book/reproduce/targets/fig3.3.md
      - "fig3.4": book/reproduce/targets/fig3.4.md
      - "carsm-ablation": book/reproduce/targets/carsm-ablation.md
      - "pg-gradient": book/reproduce/targets/pg-gradient.md
      - "fig3.5": book/reproduce/targets/fig3.5.md
      - "table4.1": book/reproduce/targets/table4.1.md
      - "table4.2": book/reproduce/targets/table4.2.md
      - "fig4.1": book/reproduce/targets/fig4.1.md
      - "fig4.2": book/reproduce/targets/fig4.2.md
      - "fig4.3": book/reproduce/targets/fig4.3.md
      - "idac-samples": book/reproduce/targets/idac-samples.md
      - "ch5.2.1": book/reproduce/targets/ch5.2.1.md
  - Python:
      - book/python.md
      - API reference: book/python-api.md
  - Performance: book/performance.md
  - Developer guide:
      - Layout: book/developer/layout.md
      - Adding an algorithm: book/developer/adding-an-algorithm.md
      - What the tests prove: book/developer/tests.md

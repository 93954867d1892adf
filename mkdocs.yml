site_name: rlnav
site_description: From a single camera, which way of learning obstacle avoidance works best?
docs_dir: docs
use_directory_urls: false
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks: [docs/hooks.py]
markdown_extensions:
  - tables
  - admonition
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.snippets: {base_path: ["."], check_paths: true}
validation:
  links:
    not_found: info          # links to ../results/... are checked by docs/hooks.py instead
    absolute_links: warn
    unrecognized_links: warn
exclude_docs: |
  hooks.py
nav:
  - Home: index.md
  - Suites, leaderboard, report: suites.md
  - Components: components.md
  - Data and cost labels: data.md
  - Supervised perception: supervised.md
  - Evaluation: evaluation.md
  - PPO: ppo.md
  - Behaviour cloning: bc.md
  - Fusion: fusion.md
  - The flight test (building, roam): flight.md
  - Results:
      - Ceilings (oracle perception): ceilings.md
      - Scaling (frames, DAgger rounds, demos, PPO steps): scaling.md
      - Route leaderboard: route-leaderboard.md
      - Fusion results: fusion-results.md
      - rlnav compare (the earlier main job): main-job-compare.md
  - Reproducibility: reproducibility.md
  - Reliability: reliability.md
  - Speed: speed.md
  - Design: design.md
  - Extending rlnav: extending.md

site_name: simcrowd
site_description: Simulation-in-the-loop evaluation of robots navigating among people
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  nav:
    omitted_files: info
    not_found: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Evaluate your planner: evaluate-your-planner.md
  - Data: data.md
  - Scenarios: scenarios.md
  - The crowd model: crowd.md
  - Planners and the MPC: planners.md
  - Predictors: predictors.md
  - Metrics: metrics.md
  - Studies, suite and reports: studies.md
  - Gymnasium environments: gym.md
  - Extending simcrowd: extending.md
  - Architecture: architecture.md
  - Results:
      - Overview: results/index.md
      - Crowd validation: results/crowd-validation.md
      - Pedestrian dynamics: results/pedestrian-dynamics.md
      - Predictor evaluation: results/predictor-evaluation.md
      - Error laws on the test folds: results/error-laws.md
      - Uncertainty in the loop: results/uncertainty-in-the-loop.md
      - Uncertainty in the loop, shipped scenes: results/uncertainty-in-the-loop-shipped.md
      - Predictors on the simulated crowd: results/predictor-on-simulated-crowd.md
      - Sanity orderings: results/sanity-orderings.md
      - Plugin start-up: results/plugin-startup.md
      - Fault battery: results/fault-battery.md
      - Reusing the counterfactual crowd: results/counterfactual-reuse.md
      - Evaluation speed: results/evaluation-speed.md
      - Social-PEC forecast speed: results/predictor-speed.md
      - MPC solve time: results/mpc-speed.md
      - OSQP termination in closed loop: results/qp-termination.md
      - QP solvers on the same QPs: results/qp-solvers.md
      - OSQP and HPIPM in closed loop: results/qp-solvers-closed-loop.md
      - The full stack against real time: results/full-stack-speed.md
      - The oracle's cost: results/oracle-cost.md
      - Structured scenes in closed loop: results/structured-closed-loop.md
      - What a lidar costs an episode: results/lidar-cost.md
      - Installing beside your own torch: results/install-keeps-torch.md

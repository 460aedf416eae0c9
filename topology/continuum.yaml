# Continuum robot (Kasaei et al., "A data-efficient neural ODE framework for optimal control of
# soft manipulators"): the paper's whole study, in simulation.
#   runtime up topology/continuum.yaml
# 1. the operator demonstrates inside the demonstration space (rods ±3 mm) until the camera has
#    recorded 9100 samples at 15 Hz; 2. the trainer fits the ANODE (p = 64, 64-32-16 ELU, ABM4)
#    to 25 random samples of them, and the MLP and NARX baselines to all of them; 3. the
#    experiments: 10 static targets (Table 1), square, circle, triangle, eight and helix, three
#    trials each (Table 2, plus the circle with full ANODE rollouts), the helix with obstacles
#    near the workspace border, and the ablation seen/unseen × open/closed loop × ANODE/MLP/NARX,
#    five trials each (Table 3), with the appendix's NODE (the ANODE with p = 0); 4. the tables, next to the paper's numbers. Deterministic
#    (simulated time): the same seed gives the same run. topology/continuum_quick.yaml is the
#    same study in miniature.
name: continuum
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

actors:
  robot:    { kind: continuum.plant, rate_hz: 150 }
  camera:   { kind: continuum.camera, rate_hz: 15, offset_ms: 1 }
  operator: { kind: continuum.operator, rate_hz: 15, offset_ms: 2 }
  controller:
    kind: continuum.controller
    rate_hz: 15
    offset_ms: 2
    params:
      models: &models
        - { kind: anode }
        - { kind: mlp }
        - { kind: narx }
        - { kind: node }         # the ANODE without augmented dimensions (appendix §6)
      # The paper's weights and bounds (docs/continuum.md); the obstacle penalty starts 1 mm
      # before the 10 mm the study scores, a margin for the camera noise and the model error.
      mppi: { samples: 500, horizon: 10, lambda: 1.0, obstacle_radius_m: 0.011 }
  trainer:
    kind: continuum.trainer
    class: async
    rate_hz: 15
    offset_ms: 3
    params:
      models: *models
      anode: { iterations: 9000 }
      baselines: { iterations: 6000 }
      out_dir: target/continuum-models
  study:
    kind: continuum.study
    on: observation
    params:
      demo_samples: 9100
      experiments:
        # Table 1: the ten static targets.
        - { label: static, table: static, scenario: static, trials: 10 }
        # Table 2: the five shapes, three trials each; the circle again with full ANODE rollouts.
        - { label: Square, table: tracking, scenario: square, trials: 3 }
        - { label: Circle, table: tracking, scenario: circle, trials: 3 }
        - { label: Triangle, table: tracking, scenario: triangle, trials: 3 }
        - { label: Eight, table: tracking, scenario: eight, trials: 3 }
        - { label: Helix, table: tracking, scenario: helix, trials: 3 }
        - { label: Circle (full rollouts), table: tracking, scenario: circle, dynamics: full, trials: 1 }
        # Obstacle avoidance on the helix near the workspace border.
        - { label: Helix + obstacles, table: obstacles, scenario: obstacle_helix, trials: 3 }
        # Table 3: the ablation, five trials each.
        - { label: MLP-C, table: ablation, scenario: seen_eight, model: mlp, trials: 5 }
        - { label: MLP-O, table: ablation, scenario: seen_eight, model: mlp, closed_loop: false, trials: 5 }
        - { label: RNN-C, table: ablation, scenario: seen_eight, model: narx, trials: 5 }
        - { label: RNN-O, table: ablation, scenario: seen_eight, model: narx, closed_loop: false, trials: 5 }
        - { label: ANODE-C, table: ablation, scenario: seen_eight, model: anode, trials: 5 }
        - { label: ANODE-O, table: ablation, scenario: seen_eight, model: anode, closed_loop: false, trials: 5 }
        - { label: MLP-C, table: ablation, scenario: unseen_eight, model: mlp, trials: 5 }
        - { label: MLP-O, table: ablation, scenario: unseen_eight, model: mlp, closed_loop: false, trials: 5 }
        - { label: RNN-C, table: ablation, scenario: unseen_eight, model: narx, trials: 5 }
        - { label: RNN-O, table: ablation, scenario: unseen_eight, model: narx, closed_loop: false, trials: 5 }
        - { label: ANODE-C, table: ablation, scenario: unseen_eight, model: anode, trials: 5 }
        - { label: ANODE-O, table: ablation, scenario: unseen_eight, model: anode, closed_loop: false, trials: 5 }
        # The appendix's NODE against the ANODE (§6: "a slight decrease in performance,
        # particularly in open-loop scenarios with previously unseen conditions"); the NODE is
        # fitted to the ANODE's 25 points. Last, so that every row above is drawn as before.
        - { label: NODE-C, table: ablation, scenario: seen_eight, model: node, trials: 5 }
        - { label: NODE-O, table: ablation, scenario: seen_eight, model: node, closed_loop: false, trials: 5 }
        - { label: NODE-C, table: ablation, scenario: unseen_eight, model: node, trials: 5 }
        - { label: NODE-O, table: ablation, scenario: unseen_eight, model: node, closed_loop: false, trials: 5 }

connections:
  - robot.tip -> camera.truth
  - robot.tip -> study.truth
  - robot.encoders -> trainer.encoders
  - operator.command -> robot.demonstration
  - controller.command -> robot.command
  - camera.observation -> controller.observation
  - camera.observation -> trainer.observation
  - camera.observation -> study.observation
  - trainer.weights -> controller.weights
  - controller.status -> study.status
  - study.setup -> operator.setup
  - study.setup -> controller.setup
  - study.setup -> trainer.setup

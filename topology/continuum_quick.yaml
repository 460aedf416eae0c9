# Continuum robot (Kasaei et al.), quick: the whole study in miniature — a short demonstration,
# short training, a few episodes — for tests and a first look. The full study is
# topology/continuum.yaml.
#   runtime up topology/continuum_quick.yaml
name: continuum_quick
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
  trainer:
    kind: continuum.trainer
    class: async
    rate_hz: 15
    offset_ms: 3
    params:
      models: *models
      anode: { iterations: 1500 }
      baselines: { iterations: 1500 }
  study:
    kind: continuum.study
    on: observation
    params:
      demo_samples: 1500
      experiments:
        - { label: static, table: static, scenario: static, trials: 2 }
        - { label: Circle, table: tracking, scenario: circle }
        - { label: ANODE-C, table: ablation, scenario: seen_eight, model: anode }
        - { label: MLP-C, table: ablation, scenario: seen_eight, model: mlp }
        - { label: ANODE-O, table: ablation, scenario: seen_eight, model: anode, closed_loop: false }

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

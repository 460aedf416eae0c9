# Soft arm (AM-I-Support, Centurelli et al., `../shared/papers/am-i-support-trpo.txt`): the
# paper's whole study. Motor babbling on the plant (3 × 10 000 samples at 0, 115 and 165 g),
# Table I's forward models (ANN with eq. 2's inputs, LSTM and ANN with eq. 3's, T = 1..4), TRPO
# for 3 M steps in the learned LSTM (Table II), then the policy on the test shapes and payloads,
# in the learned LSTM (Tables IV, VI) and on the plant (Tables V, VII). Prints every table beside
# the paper's. Settings and measured figures: docs/soft_arm.md.
#   runtime up topology/soft_arm.yaml
name: soft_arm
seed: 1
clock: sim
duration_s: 2000000      # an upper bound in simulated seconds; the study stops itself

# Two processes, exchanging messages over iceoryx2 in lockstep on simulated time: the control
# loop and the trainer (soft_arm_remote.yaml puts the trainer on another host).
nodes:
  control: { actors: [plant, mocap, babbler, policy, learned, study] }
  trainer: { actors: [trainer] }

# What the study's report is drawn from (`runtime report`: the training curve, each set's path
# against its reference, the error distributions, Tables IV–VII); written on every run of this
# file, and the report is written next to it.
record:
  path: target/runs/soft_arm/run.mcap
  topics: [study.setup, mocap.observation, plant.truth, learned.points, trainer.status, trainer.table]

actors:
  plant:   { kind: soft_arm.plant, rate_hz: 50, offset_ms: 3 }
  mocap:   { kind: soft_arm.mocap, rate_hz: 10, offset_ms: 1 }
  babbler: { kind: soft_arm.babbler, rate_hz: 10, offset_ms: 2 }
  policy:  { kind: soft_arm.policy, class: realtime, rate_hz: 10, offset_ms: 2 }
  learned:
    kind: soft_arm.learned
    rate_hz: 10
    offset_ms: 3
    params:
      model: &environment { kind: lstm, history: 3 }
  trainer:
    kind: soft_arm.trainer
    class: async
    rate_hz: 10
    offset_ms: 4
    params:
      table:
        - { kind: ann_eq2, history: 1 }
        - { kind: lstm, history: 1 }
        - { kind: ann_eq3, history: 1 }
        - { kind: ann_eq2, history: 2 }
        - { kind: lstm, history: 2 }
        - { kind: ann_eq3, history: 2 }
        - { kind: ann_eq2, history: 3 }
        - *environment
        - { kind: ann_eq3, history: 3 }
        - { kind: ann_eq2, history: 4 }
        - { kind: lstm, history: 4 }
        - { kind: ann_eq3, history: 4 }
      environment: *environment
      out_dir: target/soft-arm-models
  study:
    kind: soft_arm.study
    on: observation
    params:
      babble: { samples: 10000, payloads_g: [0, 115, 165] }
      experiments:
        # Tables IV and V: each shape twice, in the learned LSTM and on the plant.
        - { shape: lemniscate, environment: learned }
        - { shape: circle, environment: learned }
        - { shape: wavy_circle, environment: learned }
        - { shape: lemniscate, environment: plant }
        - { shape: circle, environment: plant }
        - { shape: wavy_circle, environment: plant }
        # Tables VI and VII: the 100 mm circle with payloads; 50 and 130 g unseen in babbling.
        - { shape: payload_circle, environment: learned, payload_g: 50 }
        - { shape: payload_circle, environment: learned, payload_g: 115 }
        - { shape: payload_circle, environment: learned, payload_g: 130 }
        - { shape: payload_circle, environment: learned, payload_g: 165 }
        - { shape: payload_circle, environment: plant, payload_g: 50 }
        - { shape: payload_circle, environment: plant, payload_g: 115 }
        - { shape: payload_circle, environment: plant, payload_g: 130 }
        - { shape: payload_circle, environment: plant, payload_g: 165 }

connections:
  - plant.truth -> mocap.truth
  - plant.truth -> study.truth
  - babbler.command -> plant.babble
  - policy.command -> plant.command
  - policy.command -> learned.command
  - mocap.observation -> babbler.observation
  - mocap.observation -> policy.observation
  - mocap.observation -> learned.observation
  - mocap.observation -> study.observation
  - learned.points -> policy.learned
  - learned.points -> study.learned
  - babbler.samples -> trainer.samples
  - babbler.samples -> study.samples
  - trainer.table -> study.table
  - trainer.status -> study.training
  - trainer.forward -> learned.weights
  - trainer.policy -> policy.weights
  - policy.status -> study.policy_status
  - learned.status -> study.arm_status
  - study.setup -> plant.setup
  - study.setup -> babbler.setup
  - study.setup -> policy.setup
  - study.setup -> learned.setup
  - study.setup -> trainer.setup

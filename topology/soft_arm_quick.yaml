# Soft arm (AM-I-Support, Centurelli et al.), quick: the whole study in miniature — short
# babbling, Table I for T = 1 and 3 with a small LSTM, a short TRPO run, one trial per set — for
# tests and a first look. The full study is topology/soft_arm.yaml.
#   runtime up topology/soft_arm_quick.yaml
name: soft_arm_quick
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

# Two processes, exchanging messages over iceoryx2 in lockstep on simulated time: the control
# loop and the trainer (soft_arm_remote.yaml puts the trainer on another host).
nodes:
  control: { actors: [plant, mocap, babbler, policy, learned, study] }
  trainer: { actors: [trainer] }

# What the study's report is drawn from: `runtime up ... --record RUN.mcap` records these, then
# writes the report next to the recording.
record:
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
      model: &environment { kind: lstm, history: 3, hidden: [32] }
  trainer:
    kind: soft_arm.trainer
    class: async
    rate_hz: 10
    offset_ms: 4
    params:
      table:
        - { kind: ann_eq2, history: 1 }
        - { kind: lstm, history: 1, hidden: [32] }
        - { kind: ann_eq3, history: 1 }
        - { kind: ann_eq2, history: 3 }
        - *environment
        - { kind: ann_eq3, history: 3 }
      environment: *environment
      fit: { learning_rate: 0.003, batch_size: 128, max_epochs: 30, patience: 10, lr_patience: 5 }
      envs: 4
      total_timesteps: 40960
      publish_every: 10
  study:
    kind: soft_arm.study
    on: observation
    params:
      calibration: false
      babble: { samples: 1200, payloads_g: [0, 115, 165] }
      experiments:
        - { shape: circle, environment: learned, trials: 1 }
        - { shape: circle, environment: plant, trials: 1 }
        - { shape: payload_circle, environment: learned, payload_g: 165, trials: 1 }
        - { shape: payload_circle, environment: plant, payload_g: 165, trials: 1 }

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

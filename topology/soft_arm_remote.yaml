# Soft arm, quick, with the trainer on a second host: the robot host runs the plant, the
# motion capture, the babbler, the realtime policy, the learned arm and the study; a GPU host
# runs the trainer (babbling recordings, Table I's forward models, TRPO), which needs no plant.
# The babbling samples go to it over zenoh (a queue: none is lost), the environment model and
# the policies come back and are hot-swapped at tick boundaries. The run is deterministic across
# both hosts (lockstep, coordinated from the robot's `runtime up`) and gives the same tables as
# soft_arm_quick.yaml. Mutual TLS with the certificates of `runtime certs`; only the GPU host may
# publish models (zenoh access control). The addresses are those of deploy/lab.sh's two network
# namespaces:
#   deploy/lab.sh create rtlab                        # once: namespaces rtlab-a, rtlab-b
#   runtime certs --out deploy/certs --topology topology/soft_arm_remote.yaml
#   ip netns exec rtlab-b runtime up topology/soft_arm_remote.yaml --host gpu &
#   ip netns exec rtlab-a runtime up topology/soft_arm_remote.yaml --host robot
# On two machines: put their addresses below and run the two `up` commands there. For the
# paper's sizes, take the actors of soft_arm.yaml with these hosts and nodes.
name: soft_arm_remote
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

hosts:
  robot: { listen: ["tls/10.77.0.1:7447"] }
  gpu:   { listen: ["tls/10.77.0.2:7447"] }

security:
  certificates: deploy/certs
  publishers: { trainer.forward: [gpu], trainer.policy: [gpu] }

nodes:
  control: { host: robot, actors: [plant, mocap, babbler, policy, learned, study] }
  trainer: { host: gpu, actors: [trainer] }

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

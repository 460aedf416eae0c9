# H2Arm, quick: the whole study in miniature (small networks, few episodes) for tests and a
# first look. The full study is topology/h2arm.yaml.
#   runtime up topology/h2arm_quick.yaml
name: h2arm_quick
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

# Three processes on this host; links between them go over iceoryx2 shared memory, and
# `runtime up` drives them in lockstep on simulated time (`--one-process` runs all in one).
nodes:
  control: { actors: [arm, camera, ekf, tracker, policy, llc, study] }
  planner: { actors: [planner] }
  trainer: { actors: [trainer] }

# What the study's report is drawn from: `runtime up ... --record RUN.mcap` records these, then
# writes the report next to the recording.
record:
  topics: [study.setup, study.episode, camera.observation]

actors:
  arm:     { kind: h2arm.plant, rate_hz: 100, offset_ms: 5 }
  camera:  { kind: h2arm.camera, rate_hz: 2.5 }
  ekf:     { kind: h2arm.ekf, on: observation }
  planner: { kind: bsp.planner, class: async, on: request }
  tracker: { kind: bsp.tracker, rate_hz: 2.5, offset_ms: 1 }
  policy:
    kind: gru.policy
    class: realtime
    rate_hz: 2.5
    offset_ms: 1
    params:
      models: &models
        - { name: cdl, layers: 2, hidden: 16, regressor: 3, output: cartesian }
        - { name: mdl, layers: 2, hidden: 64, regressor: 3, output: motor }
  llc:     { kind: h2arm.llc, rate_hz: 100, offset_ms: 2 }
  trainer:
    kind: bc.trainer
    class: async
    rate_hz: 2.5
    offset_ms: 3
    params:
      models: *models
      training: { epochs: 40 }
  study:
    kind: h2arm.study
    on: observation
    params:
      models: *models
      collect: { noise_free: 20, noisy: 20, noise_scales: [0.035, 0.05], corners: [1, 2], max_attempts: 120 }
      evaluate:
        - { label: CDL, controller: cdl, noise: 0.0, episodes: 8 }
        - { label: MDL, controller: mdl, noise: 0.0, episodes: 8 }
        - { label: CDL, controller: cdl, noise: 0.035, episodes: 8 }
        - { label: MDL, controller: mdl, noise: 0.035, episodes: 8 }

connections:
  - arm.blob -> camera.truth
  - llc.motors -> arm.motors
  - llc.joints -> ekf.joints
  - camera.observation -> ekf.observation
  - camera.observation -> tracker.observation
  - camera.observation -> policy.observation
  - camera.observation -> llc.observation
  - camera.observation -> trainer.observation
  - camera.observation -> study.observation
  - ekf.belief -> tracker.belief
  - ekf.belief -> policy.belief
  - tracker.request -> planner.request
  - planner.plan -> tracker.plan
  - tracker.command -> llc.teacher
  - tracker.command -> trainer.teacher
  - policy.command -> llc.policy
  - llc.reference -> trainer.motors
  - trainer.weights -> policy.weights
  - policy.status -> study.status
  - study.episode -> trainer.episodes
  - study.setup -> arm.setup
  - study.setup -> camera.setup
  - study.setup -> ekf.setup
  - study.setup -> planner.setup
  - study.setup -> tracker.setup
  - study.setup -> policy.setup
  - study.setup -> llc.setup
  - study.setup -> trainer.setup

# H2Arm, MDL retraining: train CDL and MDL on the teacher trajectories a run of h2arm.yaml saved
# (`save_dataset`), then test MDL on 40 episodes per noise level (10 per corner), no collection.
# For iterating on MDL training in ~10 min instead of the whole study:
#   runtime up topology/h2arm.yaml          # once: saves target/h2arm-models/dataset.json
#   runtime up topology/h2arm_mdl_from_dataset.yaml --one-process
# CDL is trained first, as in h2arm.yaml, so that MDL starts from the same random weights.
name: h2arm_mdl_from_dataset
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

# Three processes on this host; links between them go over iceoryx2 shared memory, and
# `runtime up` drives them in lockstep on simulated time (`--one-process` runs all in one).
nodes:
  control: { actors: [arm, camera, ekf, tracker, policy, llc, study] }
  planner: { actors: [planner] }
  trainer: { actors: [trainer] }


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
        - { name: cdl, layers: 2, hidden: 50, regressor: 3, output: cartesian }
        - { name: mdl, layers: 5, hidden: 500, regressor: 3, output: motor }
  llc:     { kind: h2arm.llc, rate_hz: 100, offset_ms: 2 }
  trainer:
    kind: bc.trainer
    class: async
    rate_hz: 2.5
    offset_ms: 3
    params:
      models: *models
      training: { epochs: 60 }
      epochs: { mdl: 25 }
      learning_rates: { mdl: 0.0005 }       # as in h2arm.yaml
      load_dataset: target/h2arm-models/dataset.json
      out_dir: target/h2arm-models/from-dataset
  study:
    kind: h2arm.study
    on: observation
    params:
      models: *models
      collect: { from_dataset: true }
      evaluate:
        - { label: MDL, controller: mdl, noise: 0.0, episodes: 40 }
        - { label: MDL, controller: mdl, noise: 0.035, episodes: 40 }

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

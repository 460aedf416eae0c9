# H2Arm: the evaluation of the study alone, on the models a run of h2arm.yaml saved.
#   runtime up topology/h2arm.yaml            # once: trains and saves target/h2arm-models/
#   runtime up topology/h2arm_evaluate.yaml   # the same test sets and table, in minutes
# No collection, no training: the trainer publishes the saved weights (`load_models`). The
# episodes' random draws differ from the full study's (its collection drew first), so the
# table is another sample of the same test sets, not a copy of the full study's.
name: h2arm_evaluate
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

# Three processes on this host; links between them go over iceoryx2 shared memory, and
# `runtime up` drives them in lockstep on simulated time (`--one-process` runs all in one).
nodes:
  control: { actors: [arm, camera, ekf, tracker, policy, llc, study] }
  planner: { actors: [planner] }
  trainer: { actors: [trainer] }

# What the study's report is drawn from (`runtime report`); written on every run of this file,
# and the report is written next to it.
record:
  path: target/runs/h2arm_evaluate/run.mcap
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
        - { name: cdl, layers: 2, hidden: 50, regressor: 3, output: cartesian }
        - { name: mdl, layers: 5, hidden: 500, regressor: 3, output: motor }
        - { name: mdl_l2, layers: 5, hidden: 500, regressor: 2, output: motor }
        - { name: mdl_l5, layers: 5, hidden: 500, regressor: 5, output: motor }
  llc:     { kind: h2arm.llc, rate_hz: 100, offset_ms: 2 }
  trainer:
    kind: bc.trainer
    class: async
    rate_hz: 2.5
    offset_ms: 3
    params:
      models: *models
      load_models: target/h2arm-models     # what h2arm.yaml saved
  study:
    kind: h2arm.study
    on: observation
    params:
      models: *models
      collect: { from_dataset: true }      # no collection: the models are trained already
      evaluate:
        # Table 1: 20 episodes per set, over the four corners.
        - { label: CDL, controller: cdl, noise: 0.0, episodes: 20 }
        - { label: MDL, controller: mdl, noise: 0.0, episodes: 20 }
        - { label: CDL, controller: cdl, noise: 0.035, episodes: 20 }
        - { label: MDL, controller: mdl, noise: 0.035, episodes: 20 }
        # BSP on the same test sets.
        - { label: BSP, controller: bsp, noise: 0.0, episodes: 20 }
        - { label: BSP, controller: bsp, noise: 0.035, episodes: 20 }
        # Extra experiments (Fig. 14): regressor length and a larger noise.
        - { label: MDL l=2, controller: mdl_l2, noise: 0.0, episodes: 20 }
        - { label: MDL l=2, controller: mdl_l2, noise: 0.035, episodes: 20 }
        - { label: MDL l=5, controller: mdl_l5, noise: 0.0, episodes: 20 }
        - { label: MDL l=5, controller: mdl_l5, noise: 0.035, episodes: 20 }
        - { label: MDL w=0.05, controller: mdl, noise: 0.05, episodes: 20 }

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

# H2Arm (Bonsignorio et al.): the paper's whole study, in simulation.
#   runtime up topology/h2arm.yaml
# 1. the BSP teacher collects 97 successful trajectories from Ref1/Ref2 (34 without, 63 with
#    Pierson–Moskowitz noise); 2. the trainer clones them into CDL (2×50 GRU → η*) and MDL
#    (5×500 GRU → motor speeds), plus MDL with regressors l = 2 and 5; 3. the 80 test episodes
#    of Table 1, BSP on the same test sets, and the extra experiments (l = 2, 5; w = 0.05);
# 4. the table, next to the paper's numbers. Deterministic (simulated time): the same seed gives
#    the same run. topology/h2arm_quick.yaml is the same study in miniature.
name: h2arm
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
  path: target/runs/h2arm/run.mcap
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
      training: { epochs: 60 }
      epochs: { mdl: 25, mdl_l2: 25, mdl_l5: 25 }
      # A smaller Adam step for the 5×500 networks: it fits them better and MDL generalises
      # to Ref3/Ref4 better (docs/h2arm.md, "MDL from Ref3/Ref4").
      learning_rates: { mdl: 0.0005, mdl_l2: 0.0005, mdl_l5: 0.0005 }
      out_dir: target/h2arm-models
      save_dataset: target/h2arm-models/dataset.json   # for h2arm_mdl_from_dataset.yaml
  study:
    kind: h2arm.study
    on: observation
    params:
      models: *models
      collect: { noise_free: 34, noisy: 63, noise_scales: [0.035, 0.05], corners: [1, 2], max_attempts: 300 }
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

# Ground robot learning from demonstration, quick: one training and one test drive of one lap
# per track, small networks trained for a few epochs, the classical learners on capped sets,
# one lap test per track — for tests and a first look. The full study is
# topology/ground_robot.yaml.
#   runtime up topology/ground_robot_quick.yaml
name: ground_robot_quick
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

# Two processes in lockstep on simulated time: the robot and the trainer
# (ground_robot_remote.yaml puts the trainer on another host).
nodes:
  robot:   { actors: [plant, lidar, driver, policy, study] }
  trainer: { actors: [trainer] }

record:
  topics: [study.setup, trainer.results, policy.status, plant.state]

actors:
  plant:  { kind: ground_robot.plant, rate_hz: 100, params: { car: &car {} } }
  lidar:  { kind: ground_robot.lidar, rate_hz: 40, offset_ms: 2, params: { lidar: &lidar {}, car: *car } }
  driver: { kind: ground_robot.driver, rate_hz: 40, offset_ms: 4, params: { car: *car, driver: &driver {} } }
  policy:
    kind: ground_robot.policy
    class: realtime
    rate_hz: 40
    offset_ms: 4
    params: { net: &net { channels: [4, 8], features: 16, hidden: 16 }, lidar: *lidar, driver: *driver }
  trainer:
    kind: ground_robot.trainer
    class: async
    rate_hz: 10
    offset_ms: 7
    params:
      net: *net
      train: { epochs: 3, seq_epochs: 2, stream: 160 }
      baselines:
        svm: { max_train: 400 }
        gp: { max_train: 200 }
        adaboost: { rounds: 10 }
  study:
    kind: ground_robot.study
    rate_hz: 10
    offset_ms: 6
    params: { train_runs: 1, test_runs: 1, laps_per_run: 1, lap_tests: 1, test_laps: 1 }

connections:
  - plant.state -> lidar.state
  - plant.state -> driver.state
  - plant.state -> study.state
  - lidar.scan -> driver.scan
  - lidar.scan -> policy.scan
  - driver.command -> plant.driver
  - policy.command -> plant.policy
  - driver.demos -> trainer.demos
  - study.requests -> trainer.requests
  - trainer.policy -> policy.weights
  - trainer.results -> study.results
  - policy.status -> study.policy
  - study.setup -> plant.setup
  - study.setup -> lidar.setup
  - study.setup -> driver.setup
  - study.setup -> policy.setup

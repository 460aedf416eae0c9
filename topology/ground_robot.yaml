# Ground robot learning from demonstration (../shared/papers/ground-robot-lfd.txt): a car-like
# robot with a 270° LIDAR on two maze tracks, a human-like driver's demonstrations, the
# ConvNet → LSTM steering policy against the ConvNet alone, the LSTM alone and five classical
# learners; both of the paper's tables next to its numbers, then closed-loop laps of the
# learned policy. docs/ground_robot.md has the choices, the results and how long it takes.
#   runtime up topology/ground_robot.yaml
name: ground_robot
seed: 1
clock: sim
duration_s: 200000       # an upper bound in simulated seconds; the study stops itself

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
    params: { net: &net {}, lidar: *lidar, driver: *driver }
  trainer:
    kind: ground_robot.trainer
    class: async
    rate_hz: 10
    offset_ms: 7
    params: { net: *net, train: { epochs: 20, seq_epochs: 20, patience: 4 } }
  study:
    kind: ground_robot.study
    rate_hz: 10
    offset_ms: 6
    params: { train_runs: 4, test_runs: 2, laps_per_run: 1, lap_tests: 5, test_laps: 2 }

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

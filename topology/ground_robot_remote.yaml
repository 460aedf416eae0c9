# Ground robot learning from demonstration, quick, with the trainer on a second host: the
# robot host runs the car, the LIDAR, the driver, the realtime policy and the study; a GPU host
# runs the trainer (demonstrations in, policy files and scores out), which needs no robot. The
# demonstrations go to it over zenoh (a queue: none is lost), the policy files come back and
# are hot-swapped at tick boundaries. Deterministic across both hosts (lockstep, coordinated
# from the robot's `runtime up`). Mutual TLS with the certificates of `runtime certs`; only
# the GPU host may publish policies. The addresses are those of deploy/lab.sh's namespaces:
#   deploy/lab.sh create rtlab                        # once: namespaces rtlab-a, rtlab-b
#   runtime certs --out deploy/certs --topology topology/ground_robot_remote.yaml
#   ip netns exec rtlab-b runtime up topology/ground_robot_remote.yaml --host gpu &
#   ip netns exec rtlab-a runtime up topology/ground_robot_remote.yaml --host robot
# For the study's scale, take the actors of ground_robot.yaml with these hosts and nodes.
name: ground_robot_remote
seed: 1
clock: sim
duration_s: 20000        # an upper bound in simulated seconds; the study stops itself

hosts:
  robot: { listen: ["tls/10.77.0.1:7447"] }
  gpu:   { listen: ["tls/10.77.0.2:7447"] }

security:
  certificates: deploy/certs
  publishers: { trainer.policy: [gpu] }

nodes:
  robot:   { host: robot, actors: [plant, lidar, driver, policy, study] }
  trainer: { host: gpu, actors: [trainer] }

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

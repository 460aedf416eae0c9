# The mass–spring–damper over two hosts with TLS: the control loop on the robot, the setpoint
# generator and the monitor on a lab machine, at the addresses deploy/lab.sh gives its two
# network namespaces. Mutual TLS with the certificates `runtime certs` makes; only the lab
# may publish setpoints (zenoh access control).
#   deploy/lab.sh demo      # creates the namespaces and certificates, runs both hosts
# On two real machines: change the addresses, copy the certificates, and run
#   runtime up topology/mass_spring_lab.yaml --host robot      (on the robot)
#   runtime up topology/mass_spring_lab.yaml --host lab        (on the lab machine)
name: mass_spring_lab
seed: 7
duration_s: 20
security:
  certificates: deploy/certs     # `runtime certs --out deploy/certs --topology THIS_FILE`
  publishers: { setpoint.setpoint: [lab] }

hosts:
  robot: { listen: ["tls/10.77.0.1:7447"] }
  lab:   { listen: ["tls/10.77.0.2:7447"] }

nodes:
  control:  { host: robot, actors: [plant, sensor, pid], restart: on-failure }
  setpoint: { host: lab, actors: [setpoint], restart: on-failure }
  monitor:  { host: lab, actors: [monitor], restart: on-failure }

actors:
  setpoint:
    kind: demo.setpoint
    rate_hz: 10
    params: { amplitude: 0.5, period_s: 4 }
  plant:
    kind: demo.mass_spring
    rate_hz: 1000
    params: { mass: 1.0, stiffness: 4.0, damping: 0.4 }
  sensor:
    kind: demo.position_sensor
    on: truth
    params: { noise_std: 0.002 }
  pid:
    kind: demo.pid
    class: realtime
    rate_hz: 500
    params: { kp: 60, ki: 20, kd: 12, limit: 40 }
  monitor:
    kind: demo.tracking_monitor
    class: async
    rate_hz: 2
    params: { episode_s: 2.5, episodes: 2 }

connections:
  - setpoint.setpoint -> pid.setpoint
  - sensor.measurement -> pid.measurement
  - pid.force -> plant.force
  - plant.position -> sensor.truth
  - sensor.measurement -> monitor.measurement
  - setpoint.setpoint -> monitor.setpoint

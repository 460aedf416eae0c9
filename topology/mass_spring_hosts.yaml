# The mass–spring–damper of mass_spring_nodes.yaml over two hosts: the control loop on the
# robot, the setpoint generator and the monitor on a lab machine. Links between the hosts go
# over zenoh; this file uses plain TCP on loopback (`insecure: true`) so it runs on one
# machine, in two terminals:
#   runtime up topology/mass_spring_hosts.yaml --host robot
#   runtime up topology/mass_spring_hosts.yaml --host lab
# deploy/lab.sh runs it across two network namespaces, and topology/h2arm_remote.yaml shows
# the TLS set-up.
name: mass_spring_hosts
seed: 7
duration_s: 20
insecure: true

hosts:
  robot: { listen: ["tcp/127.0.0.1:7611"] }
  lab:   { listen: ["tcp/127.0.0.1:7621"] }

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

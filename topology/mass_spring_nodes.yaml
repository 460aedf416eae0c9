# The mass–spring–damper of mass_spring.yaml split over three processes on this host, so that
# its links cross processes over iceoryx2 shared memory:
#   runtime up topology/mass_spring_nodes.yaml     # starts one `runtime node` per node
# The control loop (plant, sensor, PID) is one process; the setpoint generator and the monitor
# are two more, restarted if they die. The monitor ends the run after its episodes.
name: mass_spring_nodes
seed: 7
duration_s: 60

nodes:
  control:  { actors: [plant, sensor, pid], restart: on-failure }
  setpoint: { actors: [setpoint], restart: on-failure }
  monitor:  { actors: [monitor], restart: on-failure }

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

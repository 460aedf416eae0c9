# A mass–spring–damper under PID control: the runtime's generic test system.
#   runtime up topology/mass_spring.yaml            # wall clock, 5 s
#   runtime up topology/mass_spring.yaml --sim      # deterministic, prints a trace digest
name: mass_spring
seed: 7
duration_s: 5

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
    params: { episode_s: 2.5 }

connections:
  - setpoint.setpoint -> pid.setpoint
  - sensor.measurement -> pid.measurement
  - pid.force -> plant.force
  - plant.position -> sensor.truth
  - sensor.measurement -> monitor.measurement
  - setpoint.setpoint -> monitor.setpoint

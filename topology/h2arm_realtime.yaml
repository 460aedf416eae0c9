# The H2Arm policy on the realtime path: a 1 kHz GRU policy (CDL, 2 x 50, l = 3) on its own
# SCHED_FIFO thread pinned to CPU 1, while a trainer-like load keeps CPU 0 busy and new weights
# arrive every second through the hot swap. The drill stands in for the plant and camera (it
# moves the blob so that the policy acts every tick). `runtime status` shows the policy's
# wake-up latency, tick times, misses and swaps live; `runtime swap` / `runtime rollback` reach it.
#   runtime up topology/h2arm_realtime.yaml --duration 60
# The realtime bench (docs/realtime.md) runs this file next to cyclictest.
name: h2arm_realtime
seed: 1

actors:
  drill: { kind: h2arm.drill, rate_hz: 1000, cpu: 1 }
  policy:
    kind: gru.policy
    class: realtime
    rate_hz: 1000
    offset_ms: 0.5
    priority: 80
    cpu: 1
    params:
      models: &models
        - { name: cdl, layers: 2, hidden: 50, regressor: 3, output: cartesian }
      swap: { action_limit: 100.0 }
  trainer:
    kind: bc.weights_source
    class: async
    rate_hz: 1
    offset_ms: 100
    params: { models: *models }
  load: { kind: demo.load, rate_hz: 10, cpu: 0, params: { busy_ms: 95 } }

connections:
  - drill.setup -> policy.setup
  - drill.observation -> policy.observation
  - trainer.weights -> policy.weights

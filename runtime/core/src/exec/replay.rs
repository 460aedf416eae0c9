//! Replay: recorded topics fed into a topology in place of the actors that produced them.
//!
//! A replaced actor keeps its name, class and rate, so its ticks fall exactly where the live
//! actor's did; instead of computing, each tick publishes what the live actor published at that
//! time, through the same output ports (headers are stamped the same way, so the messages are
//! bit-for-bit the live ones). Everything downstream runs for real. In deterministic mode a
//! replay therefore repeats the live run's trace digest.
//!
//! Only periodic, non-async actors can be replaced: an async actor's publications are delivered
//! at its completion time, and an event-driven one's ticks depend on inputs a replay does not
//! read.

use std::collections::{HashMap, VecDeque};

use crate::actor::{ActorError, Context, DynActor};
use crate::port::{BuildError, JsonOutput, Ports};
use crate::record::Recorded;
use crate::registry::KindInfo;
use crate::topology::{ActorSpec, ExecClass, Topology, Trigger};

/// What to replay: per replaced actor, its recorded publications in order.
#[derive(Clone, Debug, Default)]
pub struct Replay {
    actors: HashMap<String, VecDeque<(u64, String, serde_json::Value)>>,
}

impl Replay {
    /// Replays `actors` of `topology` from `messages` (a recording, in file order); with no
    /// `actors`, every periodic, non-async actor whose outputs all appear in the recording.
    pub fn new(
        topology: &Topology,
        messages: &[Recorded],
        actors: Option<&[String]>,
        registry: &crate::registry::Registry,
    ) -> Result<Self, String> {
        let mut recorded: HashMap<&str, HashMap<&str, usize>> = HashMap::new();
        for m in messages {
            if let Some((actor, port)) = m.topic.trim_start_matches('/').split_once('/') {
                *recorded.entry(actor).or_default().entry(port).or_default() += 1;
            }
        }
        let replaceable = |a: &ActorSpec| {
            matches!(a.trigger, Trigger::Rate { .. }) && a.class != ExecClass::Async
        };
        let chosen: Vec<&ActorSpec> = match actors {
            Some(names) => names
                .iter()
                .map(|n| {
                    let a = topology
                        .actor(n)
                        .ok_or_else(|| format!("the topology has no actor `{n}`"))?;
                    if !replaceable(a) {
                        return Err(format!(
                            "actor `{n}` cannot be replayed: only periodic, non-async actors can"
                        ));
                    }
                    if !recorded.contains_key(n.as_str()) {
                        return Err(format!("the recording has no topic of actor `{n}`"));
                    }
                    Ok(a)
                })
                .collect::<Result<_, _>>()?,
            None => topology
                .actors
                .iter()
                .filter(|a| replaceable(a))
                .filter(|a| {
                    let outputs: Vec<&str> = registry
                        .get(&a.kind)
                        .map(|k| {
                            k.ports
                                .iter()
                                .filter(|p| p.direction == crate::port::Direction::Out)
                                .map(|p| p.name)
                                .collect()
                        })
                        .unwrap_or_default();
                    !outputs.is_empty()
                        && recorded
                            .get(a.name.as_str())
                            .is_some_and(|r| outputs.iter().all(|o| r.contains_key(o)))
                })
                .collect(),
        };
        if chosen.is_empty() {
            return Err("nothing to replay: no periodic actor has all its outputs recorded".into());
        }
        let mut replay = Replay::default();
        for a in &chosen {
            replay.actors.insert(a.name.clone(), VecDeque::new());
        }
        for m in messages {
            if let Some((actor, port)) = m.topic.trim_start_matches('/').split_once('/')
                && let Some(q) = replay.actors.get_mut(actor)
            {
                q.push_back((m.log_time, port.to_owned(), m.json.clone()));
            }
        }
        Ok(replay)
    }

    /// The replaced actors.
    pub fn actors(&self) -> Vec<&str> {
        let mut v: Vec<&str> = self.actors.keys().map(String::as_str).collect();
        v.sort_unstable();
        v
    }

    /// Builds the stand-in for `spec` if it is replaced.
    pub(crate) fn build(
        &self,
        spec: &ActorSpec,
        kind: &KindInfo,
        ports: &mut Ports,
    ) -> Option<Result<Box<dyn DynActor>, BuildError>> {
        let queue = self.actors.get(&spec.name)?.clone();
        let mut outputs = HashMap::new();
        for p in kind
            .ports
            .iter()
            .filter(|p| p.direction == crate::port::Direction::Out)
        {
            match (p.json_output)(ports, p.name) {
                Ok(o) => {
                    outputs.insert(p.name.to_owned(), o);
                }
                Err(e) => return Some(Err(e)),
            }
        }
        Some(Ok(Box::new(Stand { outputs, queue })))
    }
}

/// Publishes a replaced actor's recorded messages at their times.
struct Stand {
    outputs: HashMap<String, Box<dyn JsonOutput>>,
    queue: VecDeque<(u64, String, serde_json::Value)>,
}

impl DynActor for Stand {
    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let now = ctx.now().as_nanos();
        while self.queue.front().is_some_and(|(t, ..)| *t <= now) {
            let Some((_, port, json)) = self.queue.pop_front() else {
                break;
            };
            if let Some(out) = self.outputs.get_mut(&port) {
                out.publish_json(&json)
                    .map_err(|e| ActorError::failed(format!("replaying {port}: {e}")))?;
            }
        }
        Ok(())
    }
    fn start(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        Ok(())
    }
    fn stop(&mut self, _ctx: &mut Context) {}
    fn reset(&mut self, _ctx: &mut Context) {}
    fn compute_time(&self) -> Option<std::time::Duration> {
        None
    }
}

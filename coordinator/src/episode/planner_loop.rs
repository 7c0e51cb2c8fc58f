//! The planning agent of a centralized baseline in process mode: a thread of the
//! coordinator that hears the ground station's telemetry, plans from each tick, publishes the
//! assignment and wakes the world.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use citymap::scenario::Scenario;
use ipc_types::TickMsg;
use ipc_types::channels::{self, RunConfig};

/// The planning agent of a centralized baseline, in process mode: hears the states that
/// reached the ground station (the world names them on `station`; they are read from the
/// UAVs' boards), plans from each tick and that telemetry, publishes the assignment, wakes
/// the world. With
/// `kill_at_s` it dies at the first tick at or after that sim time, without a word (its node
/// goes away; the world stops waiting for plans, the UAVs keep their last assignment).
/// Returns the re-plan compute times (ms).
pub(super) fn run(
    scenario: &Scenario,
    run_id: &str,
    alloc: Box<dyn crate::planner::Allocator>,
    stop: &std::sync::atomic::AtomicBool,
    kill_at_s: Option<f64>,
) -> Result<Vec<f64>> {
    let n = scenario.n_uavs();
    let rc = RunConfig::new(run_id, n)?;
    let node = rc.node(ipc_types::ServiceNames::PLANNER_NODE)?;
    let names = rc.names.clone();
    let station_sub = channels::subscriber(&rc.station(&node)?, &names.station)?;
    let tick_sub = channels::subscriber(&rc.tick(&node)?, &names.tick)?;
    let tick_listener = channels::listener(&rc.tick_event(&node)?, &names.tick_event)?;
    let assign_pub = channels::publisher(&rc.assignment(&node)?, &names.assignment)?;
    let notifier = channels::notifier(&rc.command_event(&node)?, &names.command_event)?;
    let city = Arc::new(citymap::city::City::generate(&scenario.city, scenario.seed));
    let mut planner = crate::planner::Planner::new(scenario, city, alloc);
    let mut telemetry = crate::planner::telemetry::Telemetry::new(scenario);
    let mut boards = channels::BoardCache::new(n);
    let mut plan_ms = Vec::new();
    let mut last: Option<u64> = None;
    let mut last_hello = Instant::now() - Duration::from_secs(1);
    while !stop.load(std::sync::atomic::Ordering::SeqCst) {
        if last.is_none() && last_hello.elapsed() > Duration::from_millis(100) {
            channels::send_with(&assign_pub, |slot| {
                let m = slot.write(ipc_types::AssignmentMsg::EMPTY);
                m.plan_tick = u64::MAX;
            })
            .context("planner hello")?;
            let _ = notifier.notify();
            last_hello = Instant::now();
        }
        let mut planned = false;
        while let Some(sample) = tick_sub.receive().map_err(|e| anyhow::anyhow!("planner tick receive: {e:?}"))? {
            let msg: &TickMsg = &sample;
            if msg.version != ipc_types::PROTOCOL_VERSION || last.is_some_and(|t| msg.tick <= t) {
                continue;
            }
            if msg.flags & ipc_types::tick_flags::STOP != 0 {
                return Ok(plan_ms);
            }
            if kill_at_s.is_some_and(|s| msg.sim_time >= s - 1e-9) {
                return Ok(plan_ms);
            }
            // The world publishes the telemetry of a tick before the tick itself: hear all of it.
            while let Some(s) = station_sub.receive().map_err(|e| anyhow::anyhow!("station receive: {e:?}"))? {
                if s.version != ipc_types::PROTOCOL_VERSION {
                    continue;
                }
                let arrived: Vec<ipc_types::AgentState> =
                    s.arrivals().iter().filter_map(|a| boards.state(&rc, &node, a.id, a.board, a.tick)?.ok()).collect();
                telemetry.hear(msg.live_tasks(), &arrived);
            }
            let t0 = Instant::now();
            let outcome = planner.on_tick(msg, &telemetry);
            let took = t0.elapsed();
            if outcome.replanned {
                plan_ms.push(took.as_secs_f64() * 1e3);
            }
            let tick = msg.tick;
            channels::send_with(&assign_pub, |slot| {
                let m = slot.write(ipc_types::AssignmentMsg::EMPTY);
                m.plan_tick = tick;
                m.n_uavs = outcome.task_of.len().min(ipc_types::MAX_UAVS) as u32;
                m.compute_ns = if outcome.replanned { took.as_nanos() as u64 } else { 0 };
                for (slot, t) in m.task_of.iter_mut().zip(&outcome.task_of) {
                    *slot = *t;
                }
                for (slot, s) in m.sector_of.iter_mut().zip(&outcome.sector_of) {
                    *slot = *s;
                }
            })
            .context("planner publish")?;
            let _ = notifier.notify();
            last = Some(tick);
            planned = true;
        }
        if !planned {
            let _ = tick_listener.timed_wait(|_| {}, Duration::from_millis(20));
        }
    }
    Ok(plan_ms)
}

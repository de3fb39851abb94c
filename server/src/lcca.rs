//! What the LCCA-style frontier baseline (docs/design.md#9-baselines) needs from the
//! server: the 1-skeleton of the global complex, per-landmark observation
//! counts, a graph-Voronoi split of the skeleton into one cell per robot, and
//! shortest skeleton paths. Metric-free: only landmark ids and edges.
//!
//! A robot asks for a plan with the landmarks it sees now. Each robot's seeds
//! are the landmarks it reported most recently; a multi-source breadth-first
//! search from every robot's seeds gives each skeleton vertex to the nearest
//! robot (ties to the lower agent id), which is the robot's cell. The goal is
//! the least-observed landmark of the cell (ties: farther from the robot, then
//! lower id, so robots push outward), and the route is the shortest skeleton
//! path from one of the robot's seeds to it.

use std::collections::{HashMap, VecDeque};

use lcx_proto::LandmarkId;
pub use lcx_proto::server_api::{Plan, PlanRequest};

/// The skeleton graph: undirected adjacency over landmark ids.
#[derive(Default, Debug, Clone)]
pub struct Skeleton {
    adjacency: HashMap<LandmarkId, Vec<LandmarkId>>,
}

impl Skeleton {
    /// Adds a vertex (no-op when present).
    pub fn add_vertex(&mut self, v: LandmarkId) {
        self.adjacency.entry(v).or_default();
    }

    /// Adds an undirected edge; callers add each edge once.
    pub fn add_edge(&mut self, a: LandmarkId, b: LandmarkId) {
        self.adjacency.entry(a).or_default().push(b);
        self.adjacency.entry(b).or_default().push(a);
    }

    pub fn contains(&self, v: LandmarkId) -> bool {
        self.adjacency.contains_key(&v)
    }

    pub fn vertices(&self) -> usize {
        self.adjacency.len()
    }
}

/// Most robots whose seeds the planner keeps. A plan's cost grows with the
/// number of robots (one multi-source search over all of their seeds), and
/// any client can name any robot id, so the table is bounded: the robot that
/// asked least recently makes room. 256 is far above any team the project
/// runs (4 to 32 robots).
pub const MAX_PLANNED_ROBOTS: usize = 256;

/// Each robot's seeds (the landmarks it saw at its last plan request), at
/// most [`MAX_PLANNED_ROBOTS`] of them.
#[derive(Debug, Default)]
pub struct Seeds {
    by_robot: HashMap<u64, (Vec<LandmarkId>, u64)>,
    /// Plan requests so far: each entry remembers the one that last set it.
    requests: u64,
}

impl Seeds {
    /// Records `robot`'s seeds, evicting the least recently asking robot when full.
    pub fn record(&mut self, robot: u64, visible: Vec<LandmarkId>) {
        self.requests += 1;
        if !self.by_robot.contains_key(&robot) && self.by_robot.len() >= MAX_PLANNED_ROBOTS {
            let oldest = self
                .by_robot
                .iter()
                .min_by_key(|(_, (_, asked))| *asked)
                .map(|(&id, _)| id);
            if let Some(id) = oldest {
                self.by_robot.remove(&id);
                tracing::debug!(
                    robot = id,
                    "LCCA seeds table full: the least recent robot dropped"
                );
            }
        }
        self.by_robot.insert(robot, (visible, self.requests));
    }

    /// Robots with seeds.
    pub fn len(&self) -> usize {
        self.by_robot.len()
    }

    /// True when no robot has asked yet.
    pub fn is_empty(&self) -> bool {
        self.by_robot.is_empty()
    }

    /// The seeds by robot, as [`plan`] takes them.
    pub fn as_map(&self) -> HashMap<u64, Vec<LandmarkId>> {
        self.by_robot
            .iter()
            .map(|(&id, (v, _))| (id, v.clone()))
            .collect()
    }
}

/// Computes `agent`'s plan given every robot's current seeds.
pub fn plan(
    skeleton: &Skeleton,
    observations: &HashMap<LandmarkId, u64>,
    seeds: &HashMap<u64, Vec<LandmarkId>>,
    agent: u64,
) -> Plan {
    // Multi-source BFS: owner and distance of every reachable vertex; robots
    // in id order so ties go to the lower id.
    let mut owner: HashMap<LandmarkId, (u64, u32, Option<LandmarkId>)> = HashMap::new();
    let mut queue = VecDeque::new();
    let mut agents: Vec<&u64> = seeds.keys().collect();
    agents.sort_unstable();
    for &a in &agents {
        for &s in &seeds[a] {
            if skeleton.contains(s) && !owner.contains_key(&s) {
                owner.insert(s, (*a, 0, None));
                queue.push_back(s);
            }
        }
    }
    while let Some(v) = queue.pop_front() {
        let (a, d, _) = owner[&v];
        let mut next: Vec<LandmarkId> = skeleton.adjacency[&v].clone();
        next.sort_unstable();
        for w in next {
            if let std::collections::hash_map::Entry::Vacant(e) = owner.entry(w) {
                e.insert((a, d + 1, Some(v)));
                queue.push_back(w);
            }
        }
    }
    let cell: Vec<(LandmarkId, u32)> = owner
        .iter()
        .filter(|(_, (a, _, _))| *a == agent)
        .map(|(v, (_, d, _))| (*v, *d))
        .collect();
    let goal = cell
        .iter()
        .min_by_key(|(v, d)| {
            (
                observations.get(v).copied().unwrap_or(0),
                std::cmp::Reverse(*d),
                *v,
            )
        })
        .map(|(v, _)| *v);
    let mut route = Vec::new();
    if let Some(g) = goal {
        let mut at = Some(g);
        while let Some(v) = at {
            route.push(v);
            at = owner[&v].2;
        }
        route.reverse();
    }
    Plan {
        goal,
        route,
        cell_size: cell.len(),
    }
}

#[cfg(test)]
mod seed_tests {
    use super::*;

    #[test]
    fn the_seeds_table_stays_bounded_and_keeps_the_recent_robots() {
        let mut seeds = Seeds::default();
        for robot in 0..(MAX_PLANNED_ROBOTS as u64 + 1000) {
            seeds.record(robot, vec![1]);
        }
        assert_eq!(seeds.len(), MAX_PLANNED_ROBOTS);
        // A robot that keeps asking is never the one dropped.
        seeds.record(7, vec![2]);
        for robot in 5000..5000 + MAX_PLANNED_ROBOTS as u64 - 1 {
            seeds.record(robot, vec![1]);
        }
        assert_eq!(seeds.as_map().get(&7), Some(&vec![2]));
        assert_eq!(seeds.len(), MAX_PLANNED_ROBOTS);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path 1-2-3-4-5-6 with robot 0 at 1 and robot 1 at 6.
    fn path() -> Skeleton {
        let mut s = Skeleton::default();
        for v in 1..=6 {
            s.add_vertex(v);
        }
        for v in 1..6 {
            s.add_edge(v, v + 1);
        }
        s
    }

    #[test]
    fn the_skeleton_is_split_between_robots_and_the_goal_is_least_observed() {
        let skeleton = path();
        let observations: HashMap<u32, u64> =
            [(1, 5), (2, 4), (3, 1), (4, 1), (5, 3), (6, 9)].into();
        let seeds: HashMap<u64, Vec<u32>> = [(0, vec![1]), (1, vec![6])].into();
        let p0 = plan(&skeleton, &observations, &seeds, 0);
        assert_eq!(p0.cell_size, 3);
        assert_eq!(p0.goal, Some(3));
        assert_eq!(p0.route, vec![1, 2, 3]);
        let p1 = plan(&skeleton, &observations, &seeds, 1);
        assert_eq!(p1.goal, Some(4));
        assert_eq!(p1.route, vec![6, 5, 4]);
    }

    #[test]
    fn ties_in_observations_go_to_the_farther_landmark() {
        let skeleton = path();
        let seeds: HashMap<u64, Vec<u32>> = [(0, vec![1])].into();
        let p = plan(&skeleton, &HashMap::new(), &seeds, 0);
        assert_eq!(p.goal, Some(6));
        assert_eq!(p.route, vec![1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn a_robot_that_sees_nothing_known_gets_no_goal() {
        let seeds: HashMap<u64, Vec<u32>> = [(0, vec![99])].into();
        let p = plan(&path(), &HashMap::new(), &seeds, 0);
        assert_eq!(
            p,
            Plan {
                goal: None,
                route: vec![],
                cell_size: 0
            }
        );
    }
}

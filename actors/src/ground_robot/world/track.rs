//! The two mazes the robot drives: closed corridors of wall segments built from a
//! centreline, with forks where the corridor splits around an island and merges again.
//!
//! A track is described by its centreline (a closed polygon of straight edges), a half-width
//! per edge and the forks, and its walls are derived from that description, so the geometry
//! the driver follows ([`Track::progress`], [`Fork::offset`]) and the walls the LIDAR sees
//! cannot drift apart. Each side's wall is the centreline offset by the half-width, with
//! mitred joints (the two offset lines intersected, or a step where two collinear edges
//! differ in width), so each side is one closed loop and no ray leaks through a joint.
//!
//! A fork lies on one straight edge: the walls open at 45° to [`FORK_HALF_WIDTH_M`] on both
//! sides, a rectangular island [`ISLAND_HALF_WIDTH_M`] to either side of the centreline
//! leaves two branches of [`BRANCH_WIDTH_M`], and the walls close again. The branches' lanes
//! run [`Fork::offset_m`] to the left (branch [`LEFT`]) or the right (branch [`RIGHT`]) of the
//! centreline, easing in before the island's nose and out after its tail.
//!
//! Track 0 is 48 m around, 1.4 m wide, six left and two right turns, one fork on its first
//! straight. Track 1 is 58.2 m around: a 45° bend into a 1.2 m section, a hairpin of two
//! right turns, and two forks.

use super::{Pose, Segment, Vector2};

/// How many tracks there are (ids `0..TRACKS`).
pub const TRACKS: usize = 2;

/// The branch to the left of the lap direction.
pub const LEFT: usize = 0;
/// The branch to the right of the lap direction.
pub const RIGHT: usize = 1;
/// Branches per fork.
pub const BRANCHES: usize = 2;

/// Half the island's width, m: a 0.6 m block, wide enough that the LIDAR sees it as a wall.
pub const ISLAND_HALF_WIDTH_M: f64 = 0.3;
/// Each branch's width, m: the narrow corridor width, so a branch is as hard as a corridor.
pub const BRANCH_WIDTH_M: f64 = 1.2;
/// How far the walls open to either side of the centreline at a fork, m.
pub const FORK_HALF_WIDTH_M: f64 = ISLAND_HALF_WIDTH_M + BRANCH_WIDTH_M;
/// Open corridor between the walls' full opening and the island's ends, m: room to turn
/// into a branch.
const ISLAND_GAP_M: f64 = 0.5;
/// How far before the walls open (and after they close) a branch's lane leaves (rejoins) the
/// centreline, m.
const LANE_LEAD_M: f64 = 0.5;

/// Why a track could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TrackError {
    /// No track has this id.
    #[error("no track {id}: the tracks are 0..{TRACKS}")]
    Unknown {
        /// The id asked for.
        id: usize,
    },
}

/// A track's description: the centreline's corners (m, in lap order), the half-width of
/// each edge (edge `i` runs from corner `i` to corner `i + 1`), the forks.
struct Layout {
    corners: &'static [[f64; 2]],
    half_widths: &'static [f64],
    forks: &'static [ForkSpec],
}

/// A fork on edge `edge`, the walls opening at `from` and closed again at `to` (m along the
/// edge from its first corner).
struct ForkSpec {
    edge: usize,
    from: f64,
    to: f64,
}

const LAYOUTS: [Layout; TRACKS] = [
    // A rectangle with a notch: 14 m × 10 m, six left and two right turns.
    Layout {
        corners: &[
            [1.0, 0.0],
            [14.0, 0.0],
            [14.0, 6.0],
            [10.0, 6.0],
            [10.0, 10.0],
            [4.0, 10.0],
            [4.0, 5.0],
            [0.0, 5.0],
            [0.0, 0.0],
        ],
        half_widths: &[0.7; 9],
        forks: &[ForkSpec {
            edge: 0,
            from: 2.5,
            to: 10.5,
        }],
    },
    // A 45° bend into a narrow side, a hairpin (two right turns), two forks.
    Layout {
        corners: &[
            [1.0, 0.0],
            [11.0, 0.0],
            [14.0, 3.0],
            [14.0, 11.0],
            [8.0, 11.0],
            [8.0, 6.0],
            [5.0, 6.0],
            [5.0, 11.0],
            [0.0, 11.0],
            [0.0, 0.0],
        ],
        half_widths: &[0.7, 0.6, 0.6, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7],
        forks: &[
            ForkSpec {
                edge: 0,
                from: 2.0,
                to: 8.5,
            },
            ForkSpec {
                edge: 8,
                from: 2.0,
                to: 9.0,
            },
        ],
    },
];

/// A fork as the driver sees it: where the branches' lanes leave and rejoin the centreline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fork {
    /// Arc length where the lanes leave the centreline, m.
    pub split_s: f64,
    /// Arc length where they are back on it, m (`> split_s`: a fork never spans the lap's
    /// start).
    pub merge_s: f64,
    /// How far a lane runs from the centreline between the island's ends, m.
    pub offset_m: f64,
    /// How long a lane takes to ease out to its offset (and back), m.
    pub ramp_m: f64,
}

impl Fork {
    /// Whether arc length `s` lies between the split and the merge.
    pub fn contains(&self, s: f64) -> bool {
        (self.split_s..=self.merge_s).contains(&s)
    }

    /// The lateral offset (m, left positive) of `branch`'s lane at arc length `s`: zero
    /// outside the fork, a smooth step out and back inside.
    pub fn offset(&self, s: f64, branch: usize) -> f64 {
        if !self.contains(s) {
            return 0.0;
        }
        let smooth = |t: f64| {
            let t = t.clamp(0.0, 1.0);
            t * t * (3.0 - 2.0 * t)
        };
        let ease =
            smooth((s - self.split_s) / self.ramp_m).min(smooth((self.merge_s - s) / self.ramp_m));
        let side = if branch == LEFT { 1.0 } else { -1.0 };
        side * self.offset_m * ease
    }
}

/// One of the mazes: its walls and the centreline the driver and the lap counter measure
/// progress along.
#[derive(Clone, Debug)]
pub struct Track {
    id: usize,
    corners: Vec<Vector2<f64>>,
    /// Arc length at each corner, with the lap length last.
    arc: Vec<f64>,
    walls: Vec<Segment>,
    forks: Vec<Fork>,
}

impl Track {
    /// Track `id` (0 or 1).
    pub fn new(id: usize) -> Result<Track, TrackError> {
        let layout = LAYOUTS.get(id).ok_or(TrackError::Unknown { id })?;
        let corners: Vec<_> = layout
            .corners
            .iter()
            .map(|c| Vector2::new(c[0], c[1]))
            .collect();
        let n = corners.len();
        let mut arc = vec![0.0];
        for i in 0..n {
            let len = (corners[(i + 1) % n] - corners[i]).norm();
            arc.push(arc[i] + len);
        }
        let forks = layout
            .forks
            .iter()
            .map(|f| {
                let opening = FORK_HALF_WIDTH_M - layout.half_widths[f.edge];
                Fork {
                    split_s: arc[f.edge] + f.from - LANE_LEAD_M,
                    merge_s: arc[f.edge] + f.to + LANE_LEAD_M,
                    offset_m: ISLAND_HALF_WIDTH_M + BRANCH_WIDTH_M / 2.0,
                    ramp_m: LANE_LEAD_M + opening + ISLAND_GAP_M,
                }
            })
            .collect();
        let mut walls = Vec::new();
        for side in [1.0, -1.0] {
            walls.extend(loop_of(&side_wall(layout, &corners, side)));
        }
        for f in layout.forks {
            walls.extend(loop_of(&island(layout, &corners, f)));
        }
        Ok(Track {
            id,
            corners,
            arc,
            walls,
            forks,
        })
    }

    /// The track's id.
    pub fn id(&self) -> usize {
        self.id
    }

    /// Every wall, the corridor's two sides and the islands.
    pub fn walls(&self) -> &[Segment] {
        &self.walls
    }

    /// The forks, in lap order.
    pub fn forks(&self) -> &[Fork] {
        &self.forks
    }

    /// Where a lap starts: the centreline's first corner (mid-straight), heading along it.
    pub fn start(&self) -> Pose {
        self.pose_at(0.0, 0.0, 0.0)
    }

    /// The centreline's lap length, m.
    pub fn length(&self) -> f64 {
        self.arc[self.corners.len()]
    }

    /// The centreline point at arc length `s` (wrapped onto the lap) and the unit tangent
    /// there.
    pub fn centreline(&self, s: f64) -> (Vector2<f64>, Vector2<f64>) {
        let s = self.wrap(s);
        let n = self.corners.len();
        let i = (0..n).rev().find(|&i| self.arc[i] <= s).unwrap_or(0);
        let tangent = self.tangent(i);
        (self.corners[i] + tangent * (s - self.arc[i]), tangent)
    }

    /// The arc length of the centreline point nearest `p`, in `[0, length)`, and `p`'s
    /// signed distance from it (m, left of the lap direction positive).
    pub fn locate(&self, p: Vector2<f64>) -> (f64, f64) {
        let n = self.corners.len();
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for i in 0..n {
            let (a, t) = (self.corners[i], self.tangent(i));
            let len = self.arc[i + 1] - self.arc[i];
            let u = (p - a).dot(&t).clamp(0.0, len);
            let d = p - (a + t * u);
            let dist = d.norm_squared();
            if dist < best.0 {
                best = (dist, self.arc[i] + u, t.x * d.y - t.y * d.x);
            }
        }
        (self.wrap(best.1), best.2)
    }

    /// The arc length of the centreline point nearest `p`, in `[0, length)`.
    pub fn progress(&self, p: Vector2<f64>) -> f64 {
        self.locate(p).0
    }

    /// A pose at arc length `s` (wrapped), `lateral` m to the left of the centreline, turned
    /// `heading_offset` rad from the lap direction.
    pub fn pose_at(&self, s: f64, lateral: f64, heading_offset: f64) -> Pose {
        let (c, t) = self.centreline(s);
        let p = c + Vector2::new(-t.y, t.x) * lateral;
        Pose {
            x: p.x,
            y: p.y,
            heading: super::wrap_angle(t.y.atan2(t.x) + heading_offset),
        }
    }

    /// The walls' bounding box: min and max corner, m.
    pub fn bounds(&self) -> (Vector2<f64>, Vector2<f64>) {
        let mut lo = Vector2::repeat(f64::INFINITY);
        let mut hi = Vector2::repeat(f64::NEG_INFINITY);
        for w in &self.walls {
            for p in [w.a, w.b] {
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        (lo, hi)
    }

    /// `s` wrapped into `[0, length)` (non-finite `s` gives 0).
    fn wrap(&self, s: f64) -> f64 {
        let l = self.length();
        let w = s.rem_euclid(l);
        if w.is_finite() && w < l { w } else { 0.0 }
    }

    fn tangent(&self, i: usize) -> Vector2<f64> {
        let n = self.corners.len();
        (self.corners[(i + 1) % n] - self.corners[i]).normalize()
    }
}

/// The left (`side` 1) or right (`side` −1) wall's corners, in lap order.
fn side_wall(layout: &Layout, corners: &[Vector2<f64>], side: f64) -> Vec<Vector2<f64>> {
    let n = corners.len();
    let tangent = |i: usize| (corners[(i + 1) % n] - corners[i]).normalize();
    let normal = |i: usize| {
        let t = tangent(i);
        Vector2::new(-t.y, t.x)
    };
    let mut points = Vec::new();
    for i in 0..n {
        let prev = (i + n - 1) % n;
        let (n1, n2) = (normal(prev), normal(i));
        let (w1, w2) = (
            side * layout.half_widths[prev],
            side * layout.half_widths[i],
        );
        let det = n1.x * n2.y - n1.y * n2.x;
        if det.abs() < 1e-9 {
            // Collinear edges: a step where the width changes.
            points.push(corners[i] + n1 * w1);
            points.push(corners[i] + n2 * w2);
        } else {
            // The two offset lines n·(p − corner) = w meet here.
            let d = Vector2::new(w1 * n2.y - w2 * n1.y, n1.x * w2 - n2.x * w1) / det;
            points.push(corners[i] + d);
        }
        let mut forks: Vec<_> = layout.forks.iter().filter(|f| f.edge == i).collect();
        forks.sort_by(|a, b| a.from.total_cmp(&b.from));
        let (t, nrm, w) = (tangent(i), normal(i) * side, layout.half_widths[i]);
        for f in forks {
            let open = FORK_HALF_WIDTH_M - w;
            for (along, off) in [
                (f.from, w),
                (f.from + open, FORK_HALF_WIDTH_M),
                (f.to - open, FORK_HALF_WIDTH_M),
                (f.to, w),
            ] {
                points.push(corners[i] + t * along + nrm * off);
            }
        }
    }
    points.dedup_by(|a, b| (*a - *b).norm() < 1e-12);
    points
}

/// The island of fork `f`: a rectangle on the centreline between the walls' full openings.
fn island(layout: &Layout, corners: &[Vector2<f64>], f: &ForkSpec) -> Vec<Vector2<f64>> {
    let n = corners.len();
    let a = corners[f.edge];
    let t = (corners[(f.edge + 1) % n] - a).normalize();
    let nrm = Vector2::new(-t.y, t.x);
    let open = FORK_HALF_WIDTH_M - layout.half_widths[f.edge];
    let (s0, s1) = (f.from + open + ISLAND_GAP_M, f.to - open - ISLAND_GAP_M);
    let h = ISLAND_HALF_WIDTH_M;
    [(s0, -h), (s1, -h), (s1, h), (s0, h)]
        .iter()
        .map(|&(s, l)| a + t * s + nrm * l)
        .collect()
}

/// The closed loop of walls through `points`.
fn loop_of(points: &[Vector2<f64>]) -> impl Iterator<Item = Segment> + '_ {
    let n = points.len();
    (0..n).map(move |i| Segment {
        a: points[i],
        b: points[(i + 1) % n],
    })
}

/// Counts laps from how far the robot has come along the centreline.
///
/// Each update adds the change in [`Track::progress`] (wrapped to the shorter way round),
/// so driving backwards subtracts; a lap is counted when the distance travelled since the
/// first update reaches a new multiple of the lap length. Reversing over the start line and
/// forward again therefore counts nothing, and a change of more than a quarter lap between
/// two updates (a reset, a teleport) is not counted as travel.
#[derive(Clone, Debug)]
pub struct LapCounter {
    last: Option<f64>,
    travelled: f64,
    furthest: f64,
    laps: u32,
}

impl LapCounter {
    /// A counter that starts at the first position it is given.
    pub fn new(_track: &Track) -> LapCounter {
        LapCounter {
            last: None,
            travelled: 0.0,
            furthest: 0.0,
            laps: 0,
        }
    }

    /// Takes the robot's position; true when a lap was just completed.
    pub fn update(&mut self, track: &Track, p: Vector2<f64>) -> bool {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return false;
        }
        let s = track.progress(p);
        let len = track.length();
        if let Some(last) = self.last {
            let ds = (s - last + len / 2.0).rem_euclid(len) - len / 2.0;
            if ds.abs() <= len / 4.0 {
                self.travelled += ds;
            }
        }
        self.last = Some(s);
        self.furthest = self.furthest.max(self.travelled);
        let laps = (self.furthest / len).floor() as u32;
        let done = laps > self.laps;
        self.laps = laps;
        done
    }

    /// Laps completed.
    pub fn laps(&self) -> u32 {
        self.laps
    }

    /// Net distance along the centreline since the first update, m (negative backwards).
    pub fn travelled(&self) -> f64 {
        self.travelled
    }
}

//! The inner groups of a blocked solution: a map by key for the updates'
//! lookups, and a flat copy of every group in key order for the passes
//! over all of them, kept up to date by merging in the keys changed since
//! it was made.
//!
//! Each group is a few small arrays of its own, scattered over the heap,
//! and shared between the copies of a solution (the service clones one
//! per write). Two passes read every group on every write: the untouched
//! groups' estimates follow the junctions (`Blocks::move_estimates`), and
//! each relinearization step multiplies by `Q` ([`super::GroupProducts`]).
//! At 100,364 parameters (48,796 groups) a pass over the map waited on
//! memory for 15 to 21 ms, and the flat copy the relinearization made of
//! every group took 15 to 26 ms more, where the arithmetic of a pass is
//! 2 to 3 ms. A write changes a few hundred groups, so the copy is made
//! again by copying the runs of unchanged groups from the last copy in
//! bulk and reading only the changed ones from the map.
//!
//! The flat copy holds the same numbers as the groups, in key order,
//! whatever the map's order, so every sum over it comes out as one loop
//! over the groups in key order forms it.

use super::Group;
use std::collections::{HashMap, HashSet};
use std::sync::Arc;

/// The map type: group by key (the global latitude index of its first
/// station).
pub(super) type GroupMap = HashMap<usize, Arc<Group>, foldhash::fast::RandomState>;

/// Every group of a blocked solution, by key, with a flat copy in key
/// order that is made again only from what changed.
#[derive(Debug, Clone, Default)]
pub(super) struct Groups {
    /// The groups by key.
    map: GroupMap,
    /// The flat copy as it was last made, shared by the solution's copies
    /// until one of them changes a group.
    flat: Option<Arc<FlatGroups>>,
    /// Keys inserted or removed since `flat` was made, in any order and
    /// possibly repeated.
    changed: Vec<usize>,
}

impl std::ops::Deref for Groups {
    type Target = GroupMap;

    fn deref(&self) -> &GroupMap {
        &self.map
    }
}

impl From<GroupMap> for Groups {
    fn from(map: GroupMap) -> Self {
        Self {
            map,
            flat: None,
            changed: Vec::new(),
        }
    }
}

impl FromIterator<(usize, Arc<Group>)> for Groups {
    fn from_iter<I: IntoIterator<Item = (usize, Arc<Group>)>>(iter: I) -> Self {
        GroupMap::from_iter(iter).into()
    }
}

impl Groups {
    /// Puts `group` at `key`, in place of any group there.
    pub(super) fn insert(&mut self, key: usize, group: Arc<Group>) {
        self.map.insert(key, group);
        self.changed.push(key);
    }

    /// Takes the group at `key` out.
    pub(super) fn remove(&mut self, key: usize) -> Option<Arc<Group>> {
        self.changed.push(key);
        self.map.remove(&key)
    }

    /// The flat copy of every group as they are now, made again from the
    /// last one and the changed groups where any changed, and kept.
    pub(super) fn flat(&mut self) -> Arc<FlatGroups> {
        match &self.flat {
            Some(f) if self.changed.is_empty() => Arc::clone(f),
            _ => {
                let fresh = Arc::new(self.current());
                self.flat = Some(Arc::clone(&fresh));
                self.changed.clear();
                fresh
            }
        }
    }

    /// A flat copy to read every group but those of `skipped` from: the
    /// one last made when every group changed since is one of `skipped`
    /// (it then holds every other group as it is now), else
    /// [`Groups::flat`]. An update changes only the groups it promotes,
    /// and its settling reads every other one: so the flat copy is made
    /// once per write (for the relinearization after it), not twice.
    pub(super) fn flat_but(&mut self, skipped: &HashSet<usize>) -> Arc<FlatGroups> {
        match &self.flat {
            Some(f) if self.changed.iter().all(|k| skipped.contains(k)) => Arc::clone(f),
            _ => self.flat(),
        }
    }

    /// The flat copy of every group as they are now, without keeping it:
    /// the last one when nothing changed since.
    pub(super) fn flat_now(&self) -> Arc<FlatGroups> {
        match &self.flat {
            Some(f) if self.changed.is_empty() => Arc::clone(f),
            _ => Arc::new(self.current()),
        }
    }

    /// A flat copy of the groups as they are now: the last copy with the
    /// changed keys merged in, or every group when there is none.
    fn current(&self) -> FlatGroups {
        let mut changed = self.changed.clone();
        changed.sort_unstable();
        changed.dedup();
        let Some(last) = &self.flat else {
            let mut keys: Vec<usize> = self.map.keys().copied().collect();
            keys.sort_unstable();
            let mut out = FlatGroups::with_capacity(keys.len(), 0, 0, 0, 0);
            for key in keys {
                out.push(&self.map[&key]);
            }
            return out;
        };
        let mut out = FlatGroups::with_capacity(
            last.keys.len() + changed.len(),
            last.globals.len(),
            last.cols.len(),
            last.gain.len(),
            last.cof.len(),
        );
        let mut next = changed.iter().peekable();
        // Unchanged groups are copied in runs: `run` is the first of the
        // current run, not copied yet.
        let mut run = 0;
        for (i, &key) in last.keys.iter().enumerate() {
            if next.peek().is_none_or(|&&c| c > key) {
                continue;
            }
            out.extend_from(last, run, i);
            // Keys inserted before this one, and this one if it was
            // replaced or removed, as the map has them now.
            let mut this_changed = false;
            while let Some(&&c) = next.peek()
                && c <= key
            {
                this_changed |= c == key;
                if let Some(g) = self.map.get(&c) {
                    out.push(g);
                }
                next.next();
            }
            run = if this_changed { i + 1 } else { i };
        }
        out.extend_from(last, run, last.keys.len());
        for c in next {
            if let Some(g) = self.map.get(c) {
                out.push(g);
            }
        }
        out
    }
}

/// Every group's arrays, group after group in key order.
#[derive(Debug, PartialEq)]
pub(crate) struct FlatGroups {
    /// Each group's key.
    keys: Vec<usize>,
    /// Where each group's entries start in `globals`, `cols`, `gain` and
    /// `cof`, and after the last group where each array ends.
    starts: Vec<[usize; 4]>,
    /// The groups' global indices (k per group).
    pub(super) globals: Vec<usize>,
    /// The groups' junction columns.
    pub(super) cols: Vec<usize>,
    /// The groups' gains (k x cols, column-major).
    pub(super) gain: Vec<f64>,
    /// The groups' `N_gg^-1` (k x k).
    pub(super) cof: Vec<f64>,
}

/// One group of a [`FlatGroups`], as slices into it.
pub(crate) struct FlatGroup<'a> {
    /// The group's key.
    pub(super) key: usize,
    /// Global index of each local parameter.
    pub(super) globals: &'a [usize],
    /// Junction index of each column of the gain.
    pub(super) cols: &'a [usize],
    /// Gain (k x cols, column-major).
    pub(super) gain: &'a [f64],
    /// `N_gg^-1` (k x k).
    pub(super) cof: &'a [f64],
}

impl FlatGroups {
    fn with_capacity(groups: usize, globals: usize, cols: usize, gain: usize, cof: usize) -> Self {
        let mut starts = Vec::with_capacity(groups + 1);
        starts.push([0; 4]);
        Self {
            keys: Vec::with_capacity(groups),
            starts,
            globals: Vec::with_capacity(globals),
            cols: Vec::with_capacity(cols),
            gain: Vec::with_capacity(gain),
            cof: Vec::with_capacity(cof),
        }
    }

    /// Appends `g`.
    fn push(&mut self, g: &Group) {
        self.keys.push(g.key());
        self.globals.extend((0..g.k()).map(|a| g.global(a)));
        self.cols.extend_from_slice(&g.cols);
        self.gain.extend_from_slice(&g.gain);
        self.cof.extend_from_slice(&g.cof);
        self.close();
    }

    /// Appends groups `from..to` of `other`, in bulk.
    fn extend_from(&mut self, other: &FlatGroups, from: usize, to: usize) {
        if from >= to {
            return;
        }
        let (a, b) = (other.starts[from], other.starts[to]);
        self.keys.extend_from_slice(&other.keys[from..to]);
        self.globals.extend_from_slice(&other.globals[a[0]..b[0]]);
        self.cols.extend_from_slice(&other.cols[a[1]..b[1]]);
        self.gain.extend_from_slice(&other.gain[a[2]..b[2]]);
        self.cof.extend_from_slice(&other.cof[a[3]..b[3]]);
        let here = *self.starts.last().expect("a first start");
        self.starts
            .extend(other.starts[from + 1..=to].iter().map(|s| {
                [
                    here[0] + s[0] - a[0],
                    here[1] + s[1] - a[1],
                    here[2] + s[2] - a[2],
                    here[3] + s[3] - a[3],
                ]
            }));
    }

    /// Records where the arrays end after the group just appended.
    fn close(&mut self) {
        self.starts.push([
            self.globals.len(),
            self.cols.len(),
            self.gain.len(),
            self.cof.len(),
        ]);
    }

    /// Number of groups.
    pub(super) fn len(&self) -> usize {
        self.keys.len()
    }

    /// Group `i` in key order.
    pub(super) fn group(&self, i: usize) -> FlatGroup<'_> {
        let (a, b) = (self.starts[i], self.starts[i + 1]);
        FlatGroup {
            key: self.keys[i],
            globals: &self.globals[a[0]..b[0]],
            cols: &self.cols[a[1]..b[1]],
            gain: &self.gain[a[2]..b[2]],
            cof: &self.cof[a[3]..b[3]],
        }
    }

    /// The groups in key order.
    pub(super) fn iter(&self) -> impl Iterator<Item = FlatGroup<'_>> {
        (0..self.len()).map(|i| self.group(i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A group of `stations` stations at `key` whose numbers are made from
    /// `seed` (their values matter only in being copied where they
    /// belong).
    fn group(key: usize, stations: usize, cols: &[usize], seed: u32) -> Arc<Group> {
        let k = 2 * stations;
        let stations: Vec<usize> = (0..stations).map(|p| key + 2 * p).collect();
        let mut info = vec![0.0; k * k];
        for a in 0..k {
            info[a * k + a] = 2.0 + f64::from(seed % 7);
        }
        let coupling = (0..k * cols.len())
            .map(|i| f64::from(seed) + i as f64 / 8.0)
            .collect();
        let g = Group::new(stations, info, cols.to_vec(), coupling, || "test".into())
            .expect("a positive definite information");
        Arc::new(g)
    }

    /// A change to the map: insert (or replace) a group of one or two
    /// stations over some columns at `key`, or remove the group there;
    /// `merge` makes the flat copy after it.
    #[derive(Debug, Clone)]
    struct Change {
        key: usize,
        remove: bool,
        two_stations: bool,
        cols: Vec<usize>,
        seed: u32,
        merge: bool,
    }

    fn change() -> impl Strategy<Value = Change> {
        (
            0usize..40,
            any::<bool>(),
            any::<bool>(),
            proptest::collection::vec(0usize..30, 0..6),
            any::<u32>(),
            prop::bool::weighted(0.3),
        )
            .prop_map(|(key, remove, two_stations, mut cols, seed, merge)| {
                cols.sort_unstable();
                cols.dedup();
                Change {
                    key: 8 * key,
                    remove,
                    two_stations,
                    cols,
                    seed,
                    merge,
                }
            })
    }

    proptest! {
        /// The flat copy made from the last one and the changed keys is the
        /// one made from every group, after any changes.
        #[test]
        fn a_merged_flat_copy_is_the_fresh_one(changes in proptest::collection::vec(change(), 1..60)) {
            let mut groups = Groups::default();
            for c in &changes {
                if c.remove {
                    groups.remove(c.key);
                } else {
                    let stations = if c.two_stations { 2 } else { 1 };
                    groups.insert(c.key, group(c.key, stations, &c.cols, c.seed));
                }
                if c.merge {
                    let merged = groups.flat();
                    let fresh = Groups::from(groups.map.clone()).flat();
                    prop_assert_eq!(&*merged, &*fresh);
                }
            }
            let merged = groups.flat_now();
            let fresh = Groups::from(groups.map.clone()).flat_now();
            prop_assert_eq!(&*merged, &*fresh);
            prop_assert_eq!(merged.len(), groups.len());
        }
    }
}

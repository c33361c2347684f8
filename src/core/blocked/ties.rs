//! Which stations rows tie together: a disjoint-set forest over station
//! indices, the smallest index of a set its root, so that a group's key
//! does not depend on the order the ties were found in.

use std::collections::HashMap;

/// Disjoint sets of station indices, each root counting its set's size.
#[derive(Debug, Default)]
pub(super) struct Ties {
    /// Parent of each station in the forest; a root is its own parent.
    parent: HashMap<usize, usize>,
    /// Members of each root's set (as the caller counts them).
    size: HashMap<usize, usize>,
}

impl Ties {
    /// Whether `s` is in some set.
    pub(super) fn contains(&self, s: usize) -> bool {
        self.parent.contains_key(&s)
    }

    /// Puts `s` in a set of its own (of size 1), unless it is in one;
    /// returns whether it was new.
    pub(super) fn insert(&mut self, s: usize) -> bool {
        if self.contains(s) {
            return false;
        }
        self.parent.insert(s, s);
        self.size.insert(s, 1);
        true
    }

    /// The root of `s`'s set (compressing the path to it).
    pub(super) fn root(&mut self, mut s: usize) -> usize {
        while self.parent[&s] != s {
            let up = self.parent[&self.parent[&s]];
            self.parent.insert(s, up);
            s = up;
        }
        s
    }

    /// Joins the sets of `a` and `b`; the smaller root becomes the root.
    pub(super) fn tie(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.root(a), self.root(b));
        if ra != rb {
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.parent.insert(hi, lo);
            let merged = self.size[&lo] + self.size[&hi];
            self.size.insert(lo, merged);
        }
    }

    /// The size of the set whose root is `r`.
    pub(super) fn size(&self, r: usize) -> usize {
        self.size[&r]
    }

    /// Takes `n` members out of the count of root `r`'s set (they left it).
    pub(super) fn shrink(&mut self, r: usize, n: usize) {
        *self.size.get_mut(&r).expect("a root's size") -= n;
    }
}

#[cfg(test)]
mod tests {
    use super::Ties;

    #[test]
    fn the_smallest_station_is_the_root_whatever_the_order() {
        let mut t = Ties::default();
        for s in [9, 4, 7, 2] {
            assert!(t.insert(s));
        }
        assert!(!t.insert(4));
        t.tie(9, 7);
        t.tie(7, 4);
        assert_eq!(t.root(9), 4);
        assert_eq!(t.size(4), 3);
        t.tie(2, 9);
        assert_eq!([t.root(9), t.root(7), t.root(4), t.root(2)], [2; 4]);
        assert_eq!(t.size(2), 4);
        t.shrink(2, 1);
        assert_eq!(t.size(2), 3);
    }
}

//! Line-request bookkeeping: the device's line counter is a u8 that wraps 255 → 0, so the host
//! counts 256-line blocks itself and classifies every request.

/// What a reqLine means for the host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// The next line: `abs` is its number counted from 0 since reqStart, across wraps.
    New { abs: u64 },
    /// The device asks again for the line it asked for last (a lost or rejected cnfLine).
    Repeat { abs: u64 },
    /// Neither the last line nor the next one.
    OutOfSequence { got: u8, expected: u8 },
}

/// Counts line requests across the u8 wrap.
#[derive(Debug, Clone, Default)]
pub struct LineTracker {
    last: Option<u64>,
}

impl LineTracker {
    pub fn new() -> LineTracker {
        LineTracker::default()
    }

    /// The absolute number of the last request accepted as new.
    pub fn last(&self) -> Option<u64> {
        self.last
    }

    pub fn classify(&mut self, line: u8) -> Request {
        let next = self.last.map_or(0, |l| l + 1);
        if line == next as u8 {
            self.last = Some(next);
            return Request::New { abs: next };
        }
        match self.last {
            Some(last) if line == last as u8 => Request::Repeat { abs: last },
            _ => Request::OutOfSequence {
                got: line,
                expected: next as u8,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_across_the_wrap() {
        let mut t = LineTracker::new();
        for abs in 0..600u64 {
            assert_eq!(t.classify(abs as u8), Request::New { abs });
        }
        assert_eq!(t.classify(599u64 as u8), Request::Repeat { abs: 599 });
        assert_eq!(
            t.classify(3),
            Request::OutOfSequence {
                got: 3,
                expected: 600u64 as u8
            }
        );
        assert_eq!(t.classify(600u64 as u8), Request::New { abs: 600 });
    }

    #[test]
    fn first_request_must_be_zero() {
        let mut t = LineTracker::new();
        assert_eq!(
            t.classify(5),
            Request::OutOfSequence {
                got: 5,
                expected: 0
            }
        );
        assert_eq!(t.classify(0), Request::New { abs: 0 });
    }
}

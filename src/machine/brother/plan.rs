//! A needle stream checked against a machine and prepared for the wire: line bytes per pass,
//! the reqStart needle range, and navigation (back N courses, jump to a course).

use super::error::DriverError;
use super::protocol::MachineSpec;
use crate::machine::stream::{NeedleStream, Pass};

/// A validated job, ready to serve line by line.
#[derive(Debug, Clone)]
pub struct JobPlan {
    pub spec: MachineSpec,
    pub passes: Vec<Pass>,
    /// Line bytes of every pass, exactly as sent in cnfLine.
    pub lines: Vec<Vec<u8>>,
    /// A row with nothing selected (carriage-move passes and the lastLine row).
    pub blank: Vec<u8>,
    /// reqStart range: the union of every pass's working needles (start < stop).
    pub start_needle: u8,
    pub stop_needle: u8,
    /// First pass of every navigation unit (consecutive passes of one course; every cast-on or
    /// bind-off pass is a unit of its own), ascending.
    unit_starts: Vec<u32>,
}

/// Decodes lowercase or uppercase hex.
pub fn decode_hex(text: &str) -> Option<Vec<u8>> {
    if text.len() % 2 != 0 {
        return None;
    }
    (0..text.len())
        .step_by(2)
        .map(|i| {
            text.get(i..i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
        })
        .collect()
}

impl JobPlan {
    pub fn new(stream: &NeedleStream) -> Result<JobPlan, DriverError> {
        let spec = MachineSpec::from_machine_name(&stream.header.machine).ok_or_else(|| {
            DriverError::UnknownMachine {
                name: stream.header.machine.clone(),
            }
        })?;
        if stream.passes.is_empty() {
            return Err(DriverError::EmptyStream);
        }
        let n = spec.needle_count;
        let mut lines = Vec::with_capacity(stream.passes.len());
        let (mut lo, mut hi) = (u16::MAX, 0u16);
        for (i, pass) in stream.passes.iter().enumerate() {
            let invalid = |reason: String| DriverError::InvalidStream {
                pass: pass.pass,
                reason,
            };
            if pass.pass as usize != i {
                return Err(invalid(format!("is at position {i} of the stream")));
            }
            let bytes = decode_hex(&pass.selection)
                .ok_or_else(|| invalid("selection is not hex".to_string()))?;
            if bytes.len() != spec.line_bytes() {
                return Err(invalid(format!(
                    "selection has {} bytes, the machine takes {}",
                    bytes.len(),
                    spec.line_bytes()
                )));
            }
            let [a, b] = pass.working;
            if a > b || b >= n {
                return Err(invalid(format!(
                    "working needles {a}..{b} are not within 0..{}",
                    n - 1
                )));
            }
            lo = lo.min(a);
            hi = hi.max(b);
            lines.push(bytes);
        }
        // reqStart needs start < stop; a one-needle job still sweeps two.
        if lo == hi {
            if hi + 1 < n {
                hi += 1;
            } else {
                lo -= 1;
            }
        }
        let to_u8 = |v: u16| u8::try_from(v).unwrap_or(u8::MAX);
        let mut unit_starts = Vec::new();
        for (i, pass) in stream.passes.iter().enumerate() {
            let same_course =
                i > 0 && pass.course.is_some() && stream.passes[i - 1].course == pass.course;
            if !same_course {
                unit_starts.push(i as u32);
            }
        }
        Ok(JobPlan {
            spec,
            passes: stream.passes.clone(),
            lines,
            blank: vec![0; spec.line_bytes()],
            start_needle: to_u8(lo),
            stop_needle: to_u8(hi),
            unit_starts,
        })
    }

    pub fn len(&self) -> u32 {
        self.passes.len() as u32
    }

    pub fn is_empty(&self) -> bool {
        self.passes.is_empty()
    }

    pub fn course_of(&self, pass: u32) -> Option<u32> {
        self.passes.get(pass as usize).and_then(|p| p.course)
    }

    /// The pass to knit after ripping back `courses` courses from `from` (the first pass not
    /// knitted): the `courses`-th unit start before `from`, or the first pass.
    pub fn back_from(&self, from: u32, courses: u32) -> u32 {
        let before = self.unit_starts.partition_point(|&s| s < from);
        let k = courses.max(1) as usize;
        if k > before {
            0
        } else {
            self.unit_starts[before - k]
        }
    }

    /// The first pass of knitting-map course `course`.
    pub fn first_pass_of_course(&self, course: u32) -> Option<u32> {
        self.passes
            .iter()
            .position(|p| p.course == Some(course))
            .map(|i| i as u32)
    }
}

/// The name of needle `index` on a bed of `count` needles (0 = leftmost = L100 on a KH868).
pub fn needle_name(index: u16, count: u16) -> String {
    let half = count / 2;
    if index < half {
        format!("L{}", half - index)
    } else {
        format!("R{}", index - half + 1)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A synthetic stream: `passes` alternating passes over needles `lo..=hi`, with a pattern
    /// that differs per pass, courses `[None, 0, 1, 1, 2, ...]` shaped by `course_of`.
    pub(crate) fn synthetic_stream(
        passes: u32,
        lo: u16,
        hi: u16,
        course_of: impl Fn(u32) -> Option<u32>,
    ) -> NeedleStream {
        crate::machine::synthetic::needle_stream(passes, [lo, hi], course_of, |n, p| {
            (u32::from(n) * 7 + p * 3) % 5 < 2
        })
    }

    #[test]
    fn validates_and_computes_range() {
        let s = synthetic_stream(4, 60, 139, Some);
        let plan = JobPlan::new(&s).unwrap();
        assert_eq!((plan.start_needle, plan.stop_needle), (60, 139));
        assert_eq!(plan.lines[1].len(), 25);

        let mut bad = s.clone();
        bad.passes[2].selection.truncate(10);
        assert!(matches!(
            JobPlan::new(&bad),
            Err(DriverError::InvalidStream { pass: 2, .. })
        ));
        let mut wide = s.clone();
        wide.passes[0].working = [0, 200];
        assert!(JobPlan::new(&wide).is_err());
        let mut other = s;
        other.header.machine = "svr093".into();
        assert!(matches!(
            JobPlan::new(&other),
            Err(DriverError::UnknownMachine { .. })
        ));
    }

    #[test]
    fn back_and_jump_follow_course_units() {
        // passes: 0 None, 1 None, 2..=3 course 0, 4..=5 course 1, 6 course 2, 7 None
        let courses = [
            None,
            None,
            Some(0),
            Some(0),
            Some(1),
            Some(1),
            Some(2),
            None,
        ];
        let s = synthetic_stream(8, 10, 20, |p| courses[p as usize]);
        let plan = JobPlan::new(&s).unwrap();
        assert_eq!(plan.back_from(6, 1), 4);
        assert_eq!(plan.back_from(6, 2), 2);
        assert_eq!(plan.back_from(5, 1), 4, "mid-course goes to its start");
        assert_eq!(plan.back_from(6, 3), 1);
        assert_eq!(plan.back_from(6, 99), 0);
        assert_eq!(plan.first_pass_of_course(1), Some(4));
        assert_eq!(plan.first_pass_of_course(9), None);
    }

    #[test]
    fn needle_names() {
        assert_eq!(needle_name(0, 200), "L100");
        assert_eq!(needle_name(99, 200), "L1");
        assert_eq!(needle_name(100, 200), "R1");
        assert_eq!(needle_name(199, 200), "R100");
    }
}

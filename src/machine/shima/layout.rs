//! Where things sit in a knitd DAT picture.
//!
//! Columns: a 55-pixel margin, the needle slots (slot = front needle number, from 0), a 55-pixel
//! margin. Each margin holds 20 option bars two pixels apart: left bar o at x = 49 − 2(o−1)
//! with its setting just left of it, right bar o at x = xR + 2(o−1) (xR = 55 + slots + 5) with
//! its setting just right of it. Bar pixels hold their own number — except bar 1, whose pixel
//! holds the course's direction (6 rightward, 7 leftward, 1 none) on both sides, as KnitPaint
//! and the CMU knitout-to-dat writer have it; a reader tells a course row by its bars.
//!
//! Rows (bottom first): 5 empty rows, 3 opening courses, one course per carriage pass, 3
//! closing courses, an empty row, the width line (code 1 over every pixel between the two
//! bar-1 columns).

/// Pixels of margin each side of the needle slots.
pub const MARGIN: usize = 55;
/// Option bars each side.
pub const BARS: usize = 20;
/// x of left option bar 1.
pub const LEFT_BAR1: usize = 49;
/// Empty rows below the first course.
pub const EMPTY_ROWS: usize = 5;
pub const OPENING_COURSES: usize = 3;
pub const CLOSING_COURSES: usize = 3;

/// Needle-area codes.
pub mod code {
    pub const EMPTY: u8 = 0;
    pub const WIDTH_LINE: u8 = 1;
    pub const KNIT_FRONT: u8 = 51;
    pub const KNIT_BACK: u8 = 52;
    pub const TUCK_FRONT: u8 = 11;
    pub const TUCK_BACK: u8 = 12;
    pub const MISS_FRONT: u8 = 216;
    pub const MISS_BACK: u8 = 217;
    pub const STOP: u8 = 13;
    /// Soft miss: the carrier moves with the carriage, no needle acts (kicks, and the one
    /// operation of a course that only moves a yarn: outhook, releasehook).
    pub const SOFT_MISS: u8 = 16;
    /// Knit front and back in one slot (quarter-pitch racking): the last closing course, with
    /// no yarn, clears both beds.
    pub const KNIT_FRONT_BACK: u8 = 3;
}

/// Option-bar settings (bar numbers) and their values.
pub mod bar {
    /// Both sides: 6 rightward, 7 leftward, 1 none.
    pub const DIRECTION: usize = 1;
    pub const RIGHTWARD: u8 = 6;
    pub const LEFTWARD: u8 = 7;
    pub const NO_DIRECTION: u8 = 1;
    /// R3: the carrier(s); 255 none on a knit course.
    pub const CARRIER: usize = 3;
    pub const NO_CARRIER: u8 = 255;
    /// R5: 2 = carriage move (the course goes the way the carriage last went).
    pub const CARRIAGE_MOVE: usize = 5;
    pub const MOVE: u8 = 2;
    /// R6: stitch number.
    pub const STITCH: usize = 6;
    /// R7: 11 on the last closing course (drop failure detection, sinker reset).
    pub const END: usize = 7;
    pub const LAST_COURSE: u8 = 11;
    /// R11: 101 = fabric presser on.
    pub const PRESSER: usize = 11;
    pub const PRESSER_ON: u8 = 101;
    /// R10 value of an outhook course: 100 + carrier.
    pub const GRIPPER_OUT: u8 = 100;
    /// R9: 1 on every course.
    pub const ALWAYS: usize = 9;
    /// R10: gripper, c = yarn in, 100 + c = yarn out.
    pub const GRIPPER: usize = 10;
    /// R15: 10 inhook, 20 outhook, 90 releasehook.
    pub const HOOK: usize = 15;
    pub const INHOOK: u8 = 10;
    pub const OUTHOOK: u8 = 20;
    pub const RELEASEHOOK: u8 = 90;
    /// L4: racking direction; 10 = left (racking 0), as on the opening courses.
    pub const RACKING: usize = 4;
    pub const NO_RACKING: u8 = 10;
    /// L3: 1 = quarter pitch (all-needle) racking, on the last closing course.
    pub const QUARTER_PITCH: usize = 3;
}

/// The columns of a picture with `slots` needle slots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub slots: usize,
}

impl Layout {
    pub fn width(self) -> usize {
        2 * MARGIN + self.slots
    }

    /// The layout of a picture `width` pixels wide, if it can hold one.
    pub fn from_width(width: usize) -> Option<Layout> {
        width.checked_sub(2 * MARGIN).map(|slots| Layout { slots })
    }

    /// x of needle slot `slot`.
    pub fn slot_x(self, slot: usize) -> usize {
        MARGIN + slot
    }

    /// x of left bar `o` (1-based) and of its setting.
    pub fn left_bar(self, o: usize) -> (usize, usize) {
        let x = LEFT_BAR1 - 2 * (o - 1);
        (x, x - 1)
    }

    /// x of right bar `o` (1-based) and of its setting.
    pub fn right_bar(self, o: usize) -> (usize, usize) {
        let x = MARGIN + self.slots + (MARGIN - 1 - LEFT_BAR1) + 2 * (o - 1);
        (x, x + 1)
    }

    /// The pixels of the width line: every x strictly between the two bar-1 columns.
    pub fn width_line(self) -> std::ops::Range<usize> {
        self.left_bar(1).0 + 1..self.right_bar(1).0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_fit_in_the_margins_and_mirror() {
        let l = Layout { slots: 10 };
        assert_eq!(l.width(), 120);
        assert_eq!(l.left_bar(1), (49, 48));
        assert_eq!(l.left_bar(20), (11, 10));
        let (x1, _) = l.right_bar(1);
        assert_eq!(l.width() - 1 - x1, 49);
        let (_, s20) = l.right_bar(20);
        assert!(s20 < l.width());
        assert!(l.left_bar(1).0 < l.slot_x(0) - 1);
        assert!(x1 > l.slot_x(l.slots - 1) + 1);
    }
}

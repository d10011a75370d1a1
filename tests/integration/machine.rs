//! Integration tests: machine outputs — needle streams, knitout, Shima DAT — on small
//! deterministic example maps, against golden files and the rules of the issue.
//!
//! Golden files live in `tests/golden/`; after a deliberate format change, regenerate them with
//! `KNITD_BLESS=1 cargo test --test integration machine::` and review the diff.

use std::path::{Path, PathBuf};
use std::process::Command;

use knitd::knitmap::{Direction, KnittingMap, Yarn};
use knitd::machine::knitout::{self, KnitoutProgram};
use knitd::machine::outputs::{render_targets, write_outputs};
use knitd::machine::profile::{MachineCatalog, MachineKind, MachineProfile, VBedSettings};
use knitd::machine::shima::{self, DatImage};
use knitd::machine::stream::{NeedleStream, Placement};
use knitd::machine::synthetic;

/// The small examples: name and map.
fn examples() -> Vec<(&'static str, KnittingMap)> {
    vec![
        (
            "rect-birdseye",
            synthetic::rectangle(16, 6, synthetic::birdseye),
        ),
        (
            "wedge-stripes",
            synthetic::with_yarns(synthetic::short_row_wedge(20, 6), synthetic::stripes3),
        ),
        ("two-regions", synthetic::two_regions(12, 3)),
    ]
}

fn golden_dir() -> PathBuf {
    crate::util::repo_root().join("tests/golden")
}

/// Compares `bytes` with golden file `name`, or rewrites it when `KNITD_BLESS` is set.
fn check_golden(name: &str, bytes: &[u8]) {
    let path = golden_dir().join(name);
    if std::env::var_os("KNITD_BLESS").is_some() {
        std::fs::create_dir_all(golden_dir()).unwrap();
        std::fs::write(&path, bytes).unwrap();
        return;
    }
    let want = std::fs::read(&path).unwrap_or_else(|e| {
        panic!(
            "golden file {} missing ({e}); run with KNITD_BLESS=1 to create it",
            path.display()
        )
    });
    assert!(
        want == bytes,
        "{} differs from the output; if the change is intended, re-bless with KNITD_BLESS=1",
        path.display()
    );
}

fn vbed() -> (MachineProfile, VBedSettings) {
    let cat = MachineCatalog::bundled();
    let e = cat.entry("shima-svr093").unwrap();
    (e.profile.clone(), e.vbed.clone().unwrap())
}

#[test]
fn golden_streams_knitout_and_dat() {
    let cat = MachineCatalog::bundled();
    let kh868 = cat.profile("kh868").unwrap();
    let (svr, v) = vbed();
    for (name, map) in examples() {
        let stream = NeedleStream::from_map(&map, kh868, Placement::Centered).unwrap();
        check_golden(
            &format!("{name}.needles.jsonl"),
            stream.to_jsonl().as_bytes(),
        );
        check_golden(
            &format!("{name}.instructions.txt"),
            stream.instruction_sheet().as_bytes(),
        );
        let program = knitout::from_map(&map, &svr, &v).unwrap();
        check_golden(&format!("{name}.k"), program.to_text().as_bytes());
        check_golden(&format!("{name}.dat"), &shima::write_dat(&program).unwrap());
    }
}

/// The rules for a stream of `map` on `profile`: every course once, in order, in its
/// direction over its wales; the selection is exactly the feeder-B stitches; nothing outside
/// the working range is selected; holds never overlap work; the carriage alternates; floats
/// within the profile's limit; cast-on first, bind-off last.
fn check_stream(ctx: &str, map: &KnittingMap, profile: &MachineProfile, stream: &NeedleStream) {
    let feeder_b = if profile.feeder_b == "soft" {
        Yarn::Soft
    } else {
        Yarn::Firm
    };
    assert_eq!(stream.header.needle_count, profile.needle_count);
    let wale0 = stream.header.wale0_needle;
    let by_course = map.stitches_by_course();
    let mut courses_seen = Vec::new();
    for (i, pass) in stream.passes.iter().enumerate() {
        let ctx = format!("{ctx} pass {}", pass.pass);
        let [lo, hi] = pass.working;
        for needle in 0..profile.needle_count {
            if needle < lo || needle > hi {
                assert!(
                    !pass.is_selected(needle),
                    "{ctx}: needle {needle} selected outside work"
                );
            }
        }
        for &[a, b] in &pass.hold {
            assert!(b < lo || a > hi, "{ctx}: hold {a}..={b} overlaps work");
        }
        if i > 0 {
            assert_eq!(
                pass.direction,
                stream.passes[i - 1].direction.reversed(),
                "{ctx}: carriage must alternate"
            );
        }
        let Some(course) = pass.course else {
            assert!(
                pass.selection.bytes().all(|b| b == b'0'),
                "{ctx}: only course passes select"
            );
            continue;
        };
        courses_seen.push(course);
        let run = map
            .course_order
            .iter()
            .find(|r| r.course == course)
            .unwrap();
        assert_eq!(pass.direction, run.direction, "{ctx}");
        assert_eq!(
            [lo, hi],
            [wale0 + run.first_wale as u16, wale0 + run.last_wale as u16],
            "{ctx}"
        );
        for &s in &by_course[course as usize] {
            let st = &map.stitches[s];
            let needle = wale0 + st.wale as u16;
            assert_eq!(
                pass.is_selected(needle),
                st.yarn == feeder_b,
                "{ctx}: wale {}",
                st.wale
            );
        }
        // Floats, read back from the selection: the absence of one yarn between two of its
        // stitches stays within the profile's limit.
        for want in [true, false] {
            let mut last = None;
            for needle in lo..=hi {
                if pass.is_selected(needle) == want {
                    if let Some(p) = last {
                        assert!(
                            u32::from(needle - p - 1) <= profile.max_float,
                            "{ctx}: float"
                        );
                    }
                    last = Some(needle);
                }
            }
        }
    }
    let order: Vec<u32> = map.course_order.iter().map(|r| r.course).collect();
    assert_eq!(
        courses_seen, order,
        "{ctx}: every course once, in knitting order"
    );
    let first = &stream.passes[0];
    let last = stream.passes.last().unwrap();
    assert!(
        first.course.is_none() && first.notes.iter().any(|n| n.contains("cast on")),
        "{ctx}"
    );
    assert!(
        last.course.is_none() && last.notes.iter().any(|n| n.contains("bind off")),
        "{ctx}"
    );
}

#[test]
fn selection_selects_exactly_the_feeder_b_stitches_on_every_brother() {
    let cat = MachineCatalog::bundled();
    for entry in cat
        .machines
        .iter()
        .filter(|m| m.profile.kind == MachineKind::BrotherSingleBed)
    {
        for (name, map) in examples() {
            let stream = NeedleStream::from_map(&map, &entry.profile, Placement::Centered).unwrap();
            check_stream(
                &format!("{} {name}", entry.profile.name),
                &map,
                &entry.profile,
                &stream,
            );
        }
    }
}

/// The DAT of `program` reads back pixel for pixel and decodes (with knitd's own reader) to
/// the program's passes.
fn check_dat(ctx: &str, program: &KnitoutProgram) {
    let bytes = shima::write_dat(program).unwrap();
    let img = DatImage::from_bytes(&bytes).unwrap();
    assert_eq!(img.to_bytes(), bytes, "{ctx}: every pixel round-trips");
    let courses = shima::decode_courses(&img).unwrap();
    let decoded = shima::program_steps(&courses).unwrap();
    assert_eq!(decoded, knitout::steps(program).unwrap(), "{ctx}");
}

knitd_test!(bundled_examples_give_valid_streams_knitout_and_dat, |dir| {
    // The real knitting maps of the bundled designs, through every back-end and both outside
    // checkers.
    let config = knitd::pipeline::PlanConfig::bundled().unwrap();
    let kh868 = knitd::machine::profile::builtin("kh868").unwrap();
    let (svr, v) = vbed();
    for example in ["default", "triple-peak", "sleeve", "sheet"] {
        let design =
            knitd::design::load(&crate::util::repo_root().join("examples").join(example)).unwrap();
        let plan = knitd::pipeline::plan(&design, &config, &knitd::progress::NoProgress).unwrap();
        let map = &plan.surface.map;
        let stream = NeedleStream::from_map(map, &kh868, Placement::Centered).unwrap();
        check_stream(example, map, &kh868, &stream);
        assert_eq!(
            NeedleStream::from_jsonl(&stream.to_jsonl()).unwrap(),
            stream
        );
        let program = knitout::from_map(map, &svr, &v).unwrap();
        let text = program.to_text();
        let report =
            knitout::validate(&KnitoutProgram::parse(&text).unwrap(), svr.max_float).unwrap();
        assert!(
            report.warnings.is_empty(),
            "{example}: {:?}",
            &report.warnings[..report.warnings.len().min(5)]
        );
        check_dat(example, &program);
        run_knitout_vm(dir, example, &text);
        check_decoded_dat(dir, example, &program);
        let counts = assert_technician_counts(example, &program, svr.max_float);
        if example != "sheet" {
            // Every bundled design but the flat sheet has short rows.
            assert!(counts.turns > 0, "{example}: {counts:?}");
        }
    }
});

knitd_test!(
    triple_peak_with_a_soft_region_knits_as_a_technician_would,
    |dir| {
        // The triple-peak with a soft disc over its middle (issue 11 §4): soft stitches on held
        // short rows, several yarn regions.
        let root = crate::util::repo_root();
        let text = std::fs::read_to_string(root.join("examples/triple-peak/design.toml")).unwrap();
        let bundle = dir.join("soft-triple-peak");
        std::fs::create_dir_all(&bundle).unwrap();
        std::fs::write(
        bundle.join("design.toml"),
        format!(
            "{text}\n[[material.region]]\nlevel = 2\nsphere = {{ center = [0.0, 0.0, 15.0], radius_mm = 35.0 }}\n"
        ),
    )
    .unwrap();
        let config = knitd::pipeline::PlanConfig::bundled().unwrap();
        let design = knitd::design::load(&bundle).unwrap();
        let plan = knitd::pipeline::plan(&design, &config, &knitd::progress::NoProgress).unwrap();
        let map = &plan.surface.map;
        let levels: std::collections::BTreeSet<u8> = map.stitches.iter().map(|s| s.level).collect();
        assert!(levels.contains(&2) && levels.len() > 1, "{levels:?}");
        let (svr, v) = vbed();
        let program = knitout::from_map(map, &svr, &v).unwrap();
        let text = program.to_text();
        let report = knitout::validate(&program, svr.max_float).unwrap();
        assert!(report.warnings.is_empty(), "{:?}", report.warnings);
        check_dat("soft-triple-peak", &program);
        run_knitout_vm(dir, "soft-triple-peak", &text);
        check_decoded_dat(dir, "soft-triple-peak", &program);
        let counts = assert_technician_counts("soft-triple-peak", &program, svr.max_float);
        assert!(counts.turns > 0, "{counts:?}");
    }
);

#[test]
fn short_rows_hold_needles_and_the_sheet_says_so() {
    let map = synthetic::with_yarns(synthetic::short_row_wedge(20, 6), synthetic::birdseye);
    let kh868 = knitd::machine::profile::builtin("kh868").unwrap();
    let stream = NeedleStream::from_map(&map, &kh868, Placement::Needle(0)).unwrap();
    assert_eq!(stream.header.wale0_needle, 0);
    let deepest = stream.passes.iter().find(|p| p.course == Some(6)).unwrap();
    assert_eq!(deepest.working, [6, 13]);
    assert_eq!(deepest.hold, vec![[0, 5], [14, 19]]);
    let sheet = stream.instruction_sheet();
    assert!(
        sheet.contains("hold L100–L95 (0–5), L86–L81 (14–19)"),
        "{sheet}"
    );
    assert!(sheet.contains("move needles L95 (5) to hold (E)"));
}

#[test]
fn region_change_moves_the_carriage_and_cuts_yarn() {
    let map = synthetic::two_regions(12, 3);
    let kh868 = knitd::machine::profile::builtin("kh868").unwrap();
    let stream = NeedleStream::from_map(&map, &kh868, Placement::Centered).unwrap();
    let i = stream
        .passes
        .iter()
        .position(|p| p.is_carriage_move())
        .unwrap();
    let mv = &stream.passes[i];
    let next = &stream.passes[i + 1];
    assert_eq!(next.course, Some(3));
    assert_eq!(mv.direction, next.direction.reversed());
    assert!(mv.notes.iter().any(|n| n.contains("cut both yarns")));
    assert!(next.notes.iter().any(|n| n.contains("join the yarns")));
}

#[test]
fn jsonl_file_round_trips() {
    let dir = crate::util::TestDir::new("jsonl");
    let (_, map) = examples().remove(1);
    let kh868 = knitd::machine::profile::builtin("kh868").unwrap();
    let stream = NeedleStream::from_map(&map, &kh868, Placement::Centered).unwrap();
    let path = dir.path().join("needles.jsonl");
    knitd::atomic::write_atomic(&path, stream.to_jsonl().as_bytes()).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let first = text.lines().next().unwrap();
    let header: serde_json::Value = serde_json::from_str(first).unwrap();
    assert_eq!(header["format"], "knitd/needle-stream@1");
    assert_eq!(header["machine"], "kh868");
    assert_eq!(header["needle_count"], 200);
    assert_eq!(header["wale0_needle"], 90);
    assert_eq!(NeedleStream::from_jsonl(&text).unwrap(), stream);
}

#[test]
fn dat_round_trips_and_decodes_to_the_knitout_it_came_from() {
    let (svr, v) = vbed();
    for (name, map) in examples() {
        let program = knitout::from_map(&map, &svr, &v).unwrap();
        // Go through the text, as a machine operator's file would.
        let parsed = KnitoutProgram::parse(&program.to_text()).unwrap();
        assert_eq!(parsed, program, "{name}");
        let bytes = shima::write_dat(&parsed).unwrap();
        let img = DatImage::from_bytes(&bytes).unwrap();
        assert_eq!(img.to_bytes(), bytes, "{name}: every pixel round-trips");
        // Needle slots 0 ..= the highest needle + 1 (a stopping mark beyond it); the map's
        // wales start at needle 2, and a kick may go one needle beyond its last.
        let highest = knitout::steps(&parsed)
            .unwrap()
            .iter()
            .filter_map(|s| match s {
                knitout::Step::Pass(p) => p.ops.iter().map(|o| o.1.number).max(),
                knitout::Step::Yarn(_) => None,
            })
            .max()
            .unwrap();
        assert!(highest >= knitout::wale_needle(map.wales - 1), "{name}");
        assert_eq!(
            usize::from(img.width),
            2 * 55 + highest as usize + 2,
            "{name}: width = margins + needle slots"
        );
        let courses = shima::decode_courses(&img).unwrap();
        let decoded = shima::program_steps(&courses).unwrap();
        assert_eq!(decoded, knitout::steps(&parsed).unwrap(), "{name}");
        // Every course's passes go the course's direction, one per carrier.
        let passes: Vec<_> = decoded
            .iter()
            .filter_map(|s| match s {
                knitout::Step::Pass(p) => Some(p),
                knitout::Step::Yarn(_) => None,
            })
            .collect();
        assert!(passes.iter().all(|p| p.carriers.len() <= 1));
        assert!(passes.iter().any(|p| p.direction == Direction::Left));
    }
}

/// The Python of outside checker `name` (a virtual environment `.ci/install-checkers` makes
/// under `$KNITD_CHECKERS`, default `target/checkers`). The checkers are required: without
/// them the test fails and says how to install them.
fn checker_python(name: &str) -> PathBuf {
    let root = std::env::var_os("KNITD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| crate::util::repo_root().join("target/checkers"));
    let python = root.join(name).join("bin/python");
    assert!(
        python.is_file(),
        "the outside checker `{name}` is not installed ({} is missing): run `bash .ci/install-checkers` \
         (`.ci/run` does) — the machine tests require it",
        python.display()
    );
    python
}

/// Runs checked-in script `tests/reference/<script>` with checker `checker` on `args`; the
/// script must succeed. Returns its standard output.
fn run_reference(checker: &str, script: &str, args: &[&Path]) -> String {
    let script_path = crate::util::repo_root()
        .join("tests/reference")
        .join(script);
    let out = Command::new(checker_python(checker))
        .arg(&script_path)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{script} {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `text` on the knitout virtual machine with full validation; returns its warnings.
fn run_knitout_vm(dir: &Path, name: &str, text: &str) -> Vec<String> {
    // The virtual machine only knows the SWG091N2; our `;;Machine:` names the real machine,
    // so the checker gets the program without that optional header. Its parser knows no
    // `x-…` extensions (stitch number, presser), which set no needle or yarn operation.
    let body: String = text
        .lines()
        .filter(|l| !l.starts_with(";;Machine:") && !l.starts_with("x-"))
        .map(|l| format!("{l}\n"))
        .collect();
    let path = dir.join(format!("{name}.k"));
    std::fs::write(&path, body).unwrap();
    let stdout = run_reference("knitout-vm", "run_knitout_vm.py", &[&path]);
    let warnings: Vec<String> = stdout
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .map(String::from)
        .collect();
    if !warnings.is_empty() {
        eprintln!(
            "{name}: knitout virtual machine notes:\n{}",
            warnings.join("\n")
        );
    }
    warnings
}

/// The needle and yarn operations of a program, in order (headers, comments and settings
/// left out): what a DAT must give back.
fn operations(program: &KnitoutProgram) -> Vec<knitout::Line> {
    program
        .lines
        .iter()
        .filter(|l| matches!(l, knitout::Line::Needle { .. } | knitout::Line::Yarn(_)))
        .cloned()
        .collect()
}

/// Writes `program`'s DAT into `dir`, reads it back with the third-party decoder and checks
/// that the decoded knitout has the program's needle and yarn operations, in order, with the
/// same carriers.
fn check_decoded_dat(dir: &Path, name: &str, program: &KnitoutProgram) {
    let dat = dir.join(format!("{name}.dat"));
    std::fs::write(&dat, shima::write_dat(program).unwrap()).unwrap();
    let decoded_path = dir.join(format!("{name}.decoded.k"));
    run_reference("dat-decoder", "decode_dat.py", &[&dat, &decoded_path]);
    let decoded = KnitoutProgram::parse(&std::fs::read_to_string(&decoded_path).unwrap())
        .unwrap_or_else(|e| panic!("{name}: decoded knitout: {e}"));
    let (want, got) = (operations(program), operations(&decoded));
    if let Some(i) = (0..want.len().max(got.len())).find(|&i| want.get(i) != got.get(i)) {
        panic!(
            "{name}: the decoded DAT differs from program.k at operation {i} of {}: program.k has {:?}, the DAT gives {:?}",
            want.len(),
            want.get(i),
            got.get(i)
        );
    }
}

knitd_test!(
    knitout_passes_our_validator_and_the_outside_checkers,
    |dir| {
        let (svr, v) = vbed();
        for (name, map) in examples() {
            let program = knitout::from_map(&map, &svr, &v).unwrap();
            let text = program.to_text();
            assert!(text.starts_with(";!knitout-2\n"));
            for header in [
                ";;Machine: SVR093",
                ";;Gauge: 14",
                ";;Carriers: 1 2 3 4 5 6 7 8 9 10",
                ";;Yarn-3:",
                ";;Yarn-4:",
            ] {
                assert!(text.contains(header), "{name}: {header}");
            }
            let report =
                knitout::validate(&KnitoutProgram::parse(&text).unwrap(), svr.max_float).unwrap();
            assert!(report.longest_float <= svr.max_float);
            assert!(report.warnings.is_empty(), "{name}: {:?}", report.warnings);
            let warnings = run_knitout_vm(dir, name, &text);
            assert!(warnings.is_empty(), "{name}: {warnings:?}");
            check_decoded_dat(dir, name, &program);
            let counts = assert_technician_counts(name, &program, svr.max_float);
            if name == "wedge-stripes" {
                assert!(counts.turns > 0, "{counts:?}");
            }
        }
    }
);

knitd_test!(outputs_are_written_for_the_targets_asked, |dir| {
    let (_, map) = examples().remove(0);
    let targets = ["kh868", "shima-dat", "knitout"].map(String::from);
    let files = render_targets(
        &map,
        &targets,
        Placement::Centered,
        "shima-svr093",
        &MachineCatalog::bundled(),
    )
    .unwrap();
    let paths = write_outputs(dir, &files).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "instructions.txt",
            "needles.jsonl",
            "program.dat",
            "program.k"
        ]
    );
    assert_eq!(paths.len(), 4);
    // Writing again replaces the files in place and leaves no temporary files behind.
    write_outputs(dir, &files).unwrap();
    assert_eq!(std::fs::read_dir(dir).unwrap().count(), 4);
    let dat = std::fs::read(dir.join("program.dat")).unwrap();
    assert!(DatImage::from_bytes(&dat).is_ok());
});

/// What a V-bed technician checks on a program (issue 11 §4), counted from the program text
/// and its DAT rather than from the writer's bookkeeping.
#[derive(Debug, Default, PartialEq)]
struct TechnicianCounts {
    /// Short-row turns: courses whose neighbour needle beyond their start holds a loop of
    /// their own yarn region that they do not knit.
    turns: usize,
    turns_without_tuck: usize,
    /// Passes acting over the slot of another parked carrier (knitd's validator).
    parked_sweeps: usize,
    /// DAT courses with a releasehook (R15 = 90) that are carriage moves (R5 = 2).
    releasehooks_on_carriage_moves: usize,
    /// Needles that got their first loop from a tuck right next on the bed to another needle
    /// getting its first loop in the same pass (a bare cast-on, nothing to pull against).
    adjacent_new_tucks: usize,
    /// Passes making loops on empty needles with the presser off while no yarn is on the hook.
    new_loops_without_presser: usize,
}

/// A `; course N (D wales a..=b, yarn region r)` comment of knitd's program: direction,
/// first and last needle, region.
fn course_comment(c: &str) -> Option<(Direction, i32, i32, u32)> {
    let rest = c.strip_prefix(" course ")?;
    let (_, rest) = rest.split_once(" (")?;
    let mut words = rest.trim_end_matches(')').split_whitespace();
    let d = match words.next()? {
        "+" => Direction::Right,
        "-" => Direction::Left,
        _ => return None,
    };
    words.next()?; // "wales"
    let (a, b) = words.next()?.trim_end_matches(',').split_once("..=")?;
    let r = words.last()?.parse().ok()?;
    let needle = |w: &str| w.parse::<u32>().ok().map(knitout::wale_needle);
    Some((d, needle(a)?, needle(b)?, r))
}

fn technician_counts(program: &KnitoutProgram, max_float: u32) -> TechnicianCounts {
    use knitd::machine::knitout::{Line, NeedleOpKind, Step, YarnOp};
    use knitd::machine::shima::layout::bar;
    use std::collections::{BTreeMap, BTreeSet};
    let mut counts = TechnicianCounts {
        parked_sweeps: knitout::validate(program, max_float).unwrap().parked_sweeps,
        ..Default::default()
    };
    // Turns: walk the lines, tracking which region made each needle's loop.
    let mut loops: BTreeMap<i32, Option<u32>> = BTreeMap::new();
    let mut course: Option<(u32, i32, bool)> = None; // region, turn needle, tucked
    let finish = |course: &mut Option<(u32, i32, bool)>, counts: &mut TechnicianCounts| {
        if let Some((_, _, tucked)) = course.take() {
            counts.turns += 1;
            counts.turns_without_tuck += usize::from(!tucked);
        }
    };
    let mut region = None;
    for line in &program.lines {
        match line {
            Line::Comment(c) => {
                if let Some((d, lo, hi, r)) = course_comment(c) {
                    finish(&mut course, &mut counts);
                    region = Some(r);
                    let m = if d == Direction::Right {
                        lo - 1
                    } else {
                        hi + 1
                    };
                    if loops.get(&m) == Some(&Some(r)) {
                        course = Some((r, m, false));
                    }
                } else if !c.starts_with(" kick") {
                    finish(&mut course, &mut counts);
                    region = None;
                }
            }
            Line::Needle { kind, needle, .. } => match kind {
                NeedleOpKind::Knit | NeedleOpKind::Tuck => {
                    if let Some((_, m, tucked)) = course.as_mut() {
                        *tucked |= *kind == NeedleOpKind::Tuck && needle.number == *m;
                    }
                    loops.insert(needle.number, region);
                }
                NeedleOpKind::Drop => {
                    loops.remove(&needle.number);
                }
                NeedleOpKind::Miss => {}
            },
            _ => {}
        }
    }
    finish(&mut course, &mut counts);
    // New loops: pass by pass.
    let mut live: BTreeSet<i32> = BTreeSet::new();
    let mut hook = false;
    for step in knitout::steps(program).unwrap() {
        match step {
            Step::Yarn(YarnOp::Inhook(_)) => hook = true,
            Step::Yarn(YarnOp::Releasehook(_)) => hook = false,
            Step::Yarn(_) => {}
            Step::Pass(p) => {
                let new: Vec<i32> = p
                    .ops
                    .iter()
                    .filter(|o| o.0 == NeedleOpKind::Tuck && !live.contains(&o.1.number))
                    .map(|o| o.1.number)
                    .collect();
                counts.adjacent_new_tucks +=
                    new.iter().filter(|&&n| new.contains(&(n + 1))).count();
                if !new.is_empty() && !p.presser && !hook {
                    counts.new_loops_without_presser += 1;
                }
                for o in &p.ops {
                    match o.0 {
                        NeedleOpKind::Knit | NeedleOpKind::Tuck => {
                            live.insert(o.1.number);
                        }
                        NeedleOpKind::Drop => {
                            live.remove(&o.1.number);
                        }
                        NeedleOpKind::Miss => {}
                    }
                }
            }
        }
    }
    let img = DatImage::from_bytes(&shima::write_dat(program).unwrap()).unwrap();
    counts.releasehooks_on_carriage_moves = shima::decode_courses(&img)
        .unwrap()
        .iter()
        .filter(|c| c.r(bar::HOOK) == bar::RELEASEHOOK && c.r(bar::CARRIAGE_MOVE) == bar::MOVE)
        .count();
    counts
}

/// The counts every program must have: no turn without a tuck, no sweep over a parked
/// carrier, no releasehook on a carriage move, no bare cast-on of adjacent empty needles, no
/// new loops without the presser (unless a yarn is on the hook).
fn assert_technician_counts(
    name: &str,
    program: &KnitoutProgram,
    max_float: u32,
) -> TechnicianCounts {
    let counts = technician_counts(program, max_float);
    eprintln!("{name}: {counts:?}");
    assert_eq!(
        (
            counts.turns_without_tuck,
            counts.parked_sweeps,
            counts.releasehooks_on_carriage_moves,
            counts.adjacent_new_tucks,
            counts.new_loops_without_presser
        ),
        (0, 0, 0, 0, 0),
        "{name}: {counts:?}"
    );
    counts
}

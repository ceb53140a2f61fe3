//! `gpebo::data`: reading and writing logs of `t, u, y` (issue 10, §1).

use gpebo::data::{
    write_log, Interp, LogHeader, LogReader, LogSpec, LogWriter, Segment, MAX_LINE_BYTES,
};
use gpebo::diagnostics::InputError;
use gpebo::files::Overwrite;
use proptest::prelude::*;

type Rows = Vec<(f64, Vec<f64>, Vec<f64>)>;

/// Reads a whole log from text.
fn read_with(
    text: &[u8],
    spec: &LogSpec,
    inputs: &[&str],
    outputs: &[&str],
) -> Result<(Rows, Vec<String>), InputError> {
    let mut r = LogReader::from_reader("log.csv", text, spec, inputs, outputs)?;
    let (mut u, mut y) = (vec![0.0; inputs.len()], vec![0.0; outputs.len()]);
    let mut rows = Vec::new();
    while let Some(t) = r.next_into(&mut u, &mut y)? {
        rows.push((t, u.clone(), y.clone()));
    }
    Ok((rows, r.ignored().to_vec()))
}

fn read(text: &str) -> Result<(Rows, Vec<String>), InputError> {
    read_with(text.as_bytes(), &LogSpec::default(), &["u"], &["y"])
}

/// The error of reading `text`, with its position checked.
fn error(text: &str, line: usize, column: usize) -> InputError {
    error_with(text.as_bytes(), &LogSpec::default(), line, column)
}

fn error_with(text: &[u8], spec: &LogSpec, line: usize, column: usize) -> InputError {
    let e = read_with(text, spec, &["u"], &["y"]).expect_err("the log should be refused");
    assert_eq!(
        (e.line, e.column),
        (line, column),
        "position of: {}",
        e.one_line()
    );
    assert_eq!(e.path, "log.csv");
    e
}

fn has(e: &InputError, words: &str) {
    assert!(
        e.message.contains(words),
        "message `{}` lacks `{words}`",
        e.message
    );
}

fn help_has(e: &InputError, words: &str) {
    let h = e.help.as_deref().unwrap_or("");
    assert!(
        h.contains(words),
        "help `{h}` lacks `{words}` (message: {})",
        e.message
    );
}

// ---------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------

#[test]
fn reads_a_simple_log() {
    let (rows, ignored) = read("t,u,y\n0,1,2\n0.1,-1.5e-3,3\n").unwrap();
    assert_eq!(
        rows,
        vec![(0.0, vec![1.0], vec![2.0]), (0.1, vec![-1.5e-3], vec![3.0])]
    );
    assert!(ignored.is_empty());
}

#[test]
fn columns_in_any_order_crlf_bom_blank_and_comment_lines() {
    let text = "\u{feff}# rig 3\r\ny,t,u\r\n\r\n2,0,1\r\n# pause\r\n3,0.1,4\r\n";
    let (rows, _) = read(text).unwrap();
    assert_eq!(
        rows,
        vec![(0.0, vec![1.0], vec![2.0]), (0.1, vec![4.0], vec![3.0])]
    );
}

#[test]
fn detects_the_delimiter() {
    for (d, text) in [
        (b',', "t,u,y\n0,1,2\n1,3,4\n"),
        (b';', "t;u;y\n0;1;2\n1;3;4\n"),
        (b'\t', "t\tu\ty\n0\t1\t2\n1\t3\t4\n"),
    ] {
        let r = LogReader::from_reader(
            "log.csv",
            text.as_bytes(),
            &LogSpec::default(),
            &["u"],
            &["y"],
        )
        .unwrap();
        assert_eq!(r.delimiter(), d);
        let (rows, _) = read(text).unwrap();
        assert_eq!(rows[1], (1.0, vec![3.0], vec![4.0]), "{text:?}");
    }
    // Spaces around cells are fine with every delimiter.
    let (rows, _) = read("t , u , y\n 0 , 1 , 2 \n").unwrap();
    assert_eq!(rows, vec![(0.0, vec![1.0], vec![2.0])]);
}

#[test]
fn a_given_delimiter_overrides_detection() {
    // The header has more commas than semicolons, but the file uses `;`.
    let text = b"t;u;\"y,measured\"\n0;1;2\n";
    let spec = LogSpec::default()
        .with_delimiter(b';')
        .with_map("y", "y,measured");
    let (rows, _) = read_with(text, &spec, &["u"], &["y"]).unwrap();
    assert_eq!(rows, vec![(0.0, vec![1.0], vec![2.0])]);
    let e = read_with(
        b"t,u,y\n0,1,2\n",
        &LogSpec::default().with_delimiter(b'|'),
        &["u"],
        &["y"],
    )
    .unwrap_err();
    has(&e, "delimiter `|`");
}

#[test]
fn map_renames_and_time_option() {
    let text = b"time,coil_current,voltage\n0,2,1\n0.5,3,4\n";
    let spec = LogSpec::default()
        .with_time("time")
        .with_map("y", "coil_current")
        .with_map("u", "voltage");
    let (rows, ignored) = read_with(text, &spec, &["u"], &["y"]).unwrap();
    assert_eq!(
        rows,
        vec![(0.0, vec![1.0], vec![2.0]), (0.5, vec![4.0], vec![3.0])]
    );
    assert!(ignored.is_empty());
}

#[test]
fn two_signals_may_read_one_column() {
    let spec = LogSpec::default().with_map("y2", "y");
    let (rows, _) = read_with(b"t,u,y\n0,1,2\n", &spec, &["u"], &["y", "y2"]).unwrap();
    assert_eq!(rows, vec![(0.0, vec![1.0], vec![2.0, 2.0])]);
}

#[test]
fn extra_columns_are_listed_once() {
    let (rows, ignored) = read("t,x1_true,u,y,x2_true,x1_true,\n0,9,1,2,9,9,\n").unwrap();
    assert_eq!(rows, vec![(0.0, vec![1.0], vec![2.0])]);
    assert_eq!(ignored, ["x1_true", "x2_true"]);
    // Ignored cells are not parsed.
    let (rows, _) = read("t,u,y,note\n0,1,2,hello\n").unwrap();
    assert_eq!(rows.len(), 1);
}

#[test]
fn many_inputs_and_outputs_in_order() {
    let text = b"y2,u1,t,y1,u2\n5,1,0,4,2\n";
    let (rows, _) = read_with(text, &LogSpec::default(), &["u1", "u2"], &["y1", "y2"]).unwrap();
    assert_eq!(rows, vec![(0.0, vec![1.0, 2.0], vec![4.0, 5.0])]);
    // A model without inputs.
    let (rows, _) = read_with(b"t,y\n0,3\n", &LogSpec::default(), &[], &["y"]).unwrap();
    assert_eq!(rows, vec![(0.0, vec![], vec![3.0])]);
}

#[test]
fn quoted_cells() {
    let text = "\"t\",\"u\",\"y \"\"raw\"\"\"\n\"0\",\"1\",2\n";
    let spec = LogSpec::default().with_map("y", "y \"raw\"");
    let (rows, _) = read_with(text.as_bytes(), &spec, &["u"], &["y"]).unwrap();
    assert_eq!(rows, vec![(0.0, vec![1.0], vec![2.0])]);
}

#[test]
fn irregular_sampling_is_fine_and_summarised() {
    let mut text = String::from("t,u,y\n");
    let mut t = 0.0;
    for k in 0..200 {
        text.push_str(&format!("{t},1,2\n"));
        t += 0.01 * (1.0 + 0.5 * ((k * 7919) % 13) as f64 / 13.0);
    }
    let mut r = LogReader::from_reader(
        "log.csv",
        text.as_bytes(),
        &LogSpec::default(),
        &["u"],
        &["y"],
    )
    .unwrap();
    let s = r.finish().unwrap();
    assert_eq!(s.rows, 200);
    assert_eq!(s.t_first, 0.0);
    let m = s.median_step.unwrap();
    assert!((0.01..0.015).contains(&m), "{m}");
    assert!(s.max_step.unwrap().0 < 0.0151);
}

#[test]
fn memory_does_not_grow_with_the_log() {
    // A generated log of 10⁵ rows read through a `Read` that produces it on the fly.
    struct Gen {
        k: u64,
        line: Vec<u8>,
        pos: usize,
    }
    impl std::io::Read for Gen {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            if self.pos == self.line.len() {
                if self.k > 100_000 {
                    return Ok(0);
                }
                self.line = if self.k == 0 {
                    b"t,u,y\n".to_vec()
                } else {
                    format!("{},{},{}\n", self.k as f64 * 1e-3, self.k, 2 * self.k).into_bytes()
                };
                self.k += 1;
                self.pos = 0;
            }
            let n = out.len().min(self.line.len() - self.pos);
            out[..n].copy_from_slice(&self.line[self.pos..self.pos + n]);
            self.pos += n;
            Ok(n)
        }
    }
    let g = Gen {
        k: 0,
        line: Vec::new(),
        pos: 0,
    };
    let mut r = LogReader::from_reader("gen", g, &LogSpec::default(), &["u"], &["y"]).unwrap();
    let (mut u, mut y) = ([0.0], [0.0]);
    let mut n = 0;
    while let Some(t) = r.next_into(&mut u, &mut y).unwrap() {
        n += 1;
        assert_eq!(y[0], 2.0 * u[0]);
        assert!((t - u[0] * 1e-3).abs() < 1e-12);
    }
    assert_eq!(n, 100_000);
    assert_eq!(r.line(), 100_001);
}

// ---------------------------------------------------------------------------------------
// Bad data: message, line and column
// ---------------------------------------------------------------------------------------

#[test]
fn empty_file() {
    let e = error("", 0, 0);
    has(&e, "the file is empty");
    let e = error("\n\n# only a comment\n  \n", 0, 0);
    has(&e, "the file is empty");
}

#[test]
fn header_only() {
    let e = error("t,u,y\n", 1, 1);
    has(&e, "header but no data rows");
    assert_eq!(e.snippet(), Some("t,u,y"));
    let e = error("# log\nt,u,y\n\n# nothing\n", 2, 1);
    has(&e, "header but no data rows");
}

#[test]
fn missing_column_with_did_you_mean() {
    let e = error("t,u,Y\n0,1,2\n", 1, 1);
    has(
        &e,
        "no column `y` in the header (for the model's output `y`)",
    );
    help_has(&e, "did you mean `Y`?");
    help_has(&e, "--map y=Y");
    help_has(&e, "the columns are t, u, Y");
    let e = error("t,voltage,y\n0,1,2\n", 1, 1);
    has(
        &e,
        "no column `u` in the header (for the model's input `u`)",
    );
    help_has(&e, "rename a column with --map");
}

#[test]
fn missing_mapped_column() {
    let spec = LogSpec::default().with_map("y", "coil_curent");
    let e = error_with(b"t,u,coil_current\n0,1,2\n", &spec, 1, 1);
    has(&e, "no column `coil_curent` in the header (for the model's output `y`, renamed by `--map y=coil_curent`)");
    help_has(&e, "did you mean `coil_current`?");
}

#[test]
fn missing_time_column() {
    let e = error("time,u,y\n0,1,2\n", 1, 1);
    has(&e, "no time column `t`");
    help_has(&e, "--time");
    let e = error_with(
        b"tme,u,y\n0,1,2\n",
        &LogSpec::default().with_time("time"),
        1,
        1,
    );
    has(&e, "no time column `time` (from --time)");
    help_has(&e, "did you mean `tme`?");
}

#[test]
fn bad_map_key() {
    let spec = LogSpec::default().with_map("yy", "c");
    let e = error_with(b"t,u,y\n0,1,2\n", &spec, 0, 0);
    has(&e, "`--map yy=c`: the model has no input or output `yy`");
    help_has(&e, "did you mean `y`?");
    let spec = LogSpec::default().with_map("y", "a").with_map("y", "b");
    let e = error_with(b"t,u,y\n0,1,2\n", &spec, 0, 0);
    has(&e, "given twice");
}

#[test]
fn duplicated_needed_column() {
    let e = error("t,u,y,y\n0,1,2,3\n", 1, 7);
    has(
        &e,
        "the column `y` appears twice in the header (columns 3 and 4)",
    );
}

#[test]
fn non_numeric_cell() {
    let e = error("t,u,y\n0,1,2\n0.1,abc,3\n", 3, 5);
    has(&e, "`abc` in column `u` is not a number");
    assert_eq!(e.snippet(), Some("abc"));
    let e = error("t,u,y\n0,1,2\n0.1, 2 m ,3\n", 3, 6);
    has(&e, "`2 m` in column `u` is not a number");
}

#[test]
fn decimal_comma_gets_advice() {
    let e = error("t;u;y\n0;1,5;2\n", 2, 3);
    has(&e, "`1,5` in column `u` is not a number");
    help_has(&e, "decimal commas");
}

#[test]
fn nan_and_infinity() {
    for (cell, why) in [
        ("NaN", "missing or invalid"),
        ("inf", "missing or invalid"),
        ("-Infinity", "missing or invalid"),
        ("1e400", "too large"),
    ] {
        let e = error(&format!("t,u,y\n0,1,2\n0.1,1,{cell}\n"), 3, 7);
        has(
            &e,
            &format!("`{cell}` in column `y` is not a finite number"),
        );
        has(&e, why);
    }
    let e = error("t,u,y\nnan,1,2\n", 2, 1);
    has(&e, "`nan` in column `t` is not a finite number");
}

#[test]
fn empty_cell() {
    let e = error("t,u,y\n0,1,2\n0.1,,3\n", 3, 5);
    has(&e, "empty cell in column `u`");
}

#[test]
fn time_not_strictly_increasing() {
    let e = error("t,u,y\n0,1,2\n0.1,1,2\n0.1,1,2\n", 4, 1);
    has(&e, "time does not increase: 0.1 after 0.1 on line 3");
    assert_eq!(e.snippet(), Some("0.1"));
    let e = error("t,u,y\n0,1,2\n0.2,1,2\n# c\n  0.15,1,2\n", 5, 3);
    has(&e, "time does not increase: 0.15 after 0.2 on line 3");
}

fn gappy() -> String {
    let mut text = String::from("t,u,y\n");
    for k in 0..50 {
        text.push_str(&format!("{},1,2\n", k as f64 * 0.1));
    }
    // A jump of 2.0 (20 median steps) ending on line 53, then more regular rows.
    for k in 0..20 {
        text.push_str(&format!("{},1,2\n", 6.9 + k as f64 * 0.1));
    }
    text
}

#[test]
fn a_gap_is_an_error_unless_allowed() {
    let text = gappy();
    let e = error(&text, 52, 1);
    has(&e, "a gap in the sampling: time jumps from 4.9 (line 51) to 6.9, a step of 2, 20 times the median step 0.1");
    help_has(&e, "--allow-gaps");
    assert_eq!(e.snippet(), Some("6.9"));
    let (rows, _) = read_with(
        text.as_bytes(),
        &LogSpec::default().with_allow_gaps(true),
        &["u"],
        &["y"],
    )
    .unwrap();
    assert_eq!(rows.len(), 70);
    // A larger factor accepts it too; 10× exactly is not a gap.
    assert!(read_with(
        text.as_bytes(),
        &LogSpec::default().with_gap_factor(25.0),
        &["u"],
        &["y"]
    )
    .is_ok());
    let e = read_with(
        b"t,u,y\n0,1,2\n",
        &LogSpec::default().with_gap_factor(0.5),
        &["u"],
        &["y"],
    )
    .unwrap_err();
    has(&e, "gap factor");
}

#[test]
fn the_gap_is_reported_at_the_end_and_sticks() {
    let text = gappy();
    let mut r = LogReader::from_reader(
        "log.csv",
        text.as_bytes(),
        &LogSpec::default(),
        &["u"],
        &["y"],
    )
    .unwrap();
    let (mut u, mut y) = ([0.0], [0.0]);
    let mut n = 0;
    let e = loop {
        match r.next_into(&mut u, &mut y) {
            Ok(Some(_)) => n += 1,
            Ok(None) => panic!("the gap was not reported"),
            Err(e) => break e,
        }
    };
    assert_eq!(n, 70, "every row is delivered before the end-of-log check");
    let again = r.next_into(&mut u, &mut y).unwrap_err();
    assert_eq!(again.one_line(), e.one_line());
    assert!(r.finish().is_err());
}

#[test]
fn wrong_number_of_fields() {
    let e = error("t,u,y\n0,1,2\n0.1,1\n", 3, 6);
    has(&e, "the row has 2 fields; the header has 3 (missing: y)");
    help_has(&e, "separated by `,`");
    let e = error("t,u,y\n0,1,2\n0.1,1,2,3,4\n", 3, 9);
    has(&e, "the row has 5 fields; the header has 3");
    assert_eq!(e.snippet(), Some("3,4"));
    let e = error("t;u;y\n0;1;2\n0.1,1,2\n", 3, 8);
    has(&e, "the row has 1 field; the header has 3");
    help_has(&e, "separated by `;`");
}

#[test]
fn bad_quotes() {
    let e = error("t,u,y\n0,\"1,2\n", 2, 3);
    has(&e, "a quoted cell is not closed on its line");
    let e = error("t,u,y\n0,\"1\"x,2\n", 2, 6);
    has(&e, "text after a quoted cell's closing quote");
}

#[test]
fn too_long_a_line() {
    let mut text = b"t,u,y\n0,1,2\n".to_vec();
    text.extend(std::iter::repeat_n(b'1', MAX_LINE_BYTES + 10));
    let e = error_with(&text, &LogSpec::default(), 3, 1);
    has(&e, &format!("line 3 is longer than {MAX_LINE_BYTES} bytes"));
    // An endless line without a newline (a `/dev/zero`) ends the same way, not in memory.
    let zeros = std::io::repeat(0u8);
    let e = LogReader::from_reader("zero", zeros, &LogSpec::default(), &["u"], &["y"]).unwrap_err();
    assert_eq!((e.line, e.column), (1, 1));
    has(&e, "line 1 is longer");
}

#[test]
fn not_utf8() {
    let e = error_with(b"t,u,y\n0,1,\xff2\n", &LogSpec::default(), 2, 5);
    has(&e, "line 2 is not UTF-8 text");
}

#[test]
fn reading_a_file_folder_missing_file_and_fifo() {
    let dir = tempfile::tempdir().unwrap();
    let spec = LogSpec::default();
    let e = LogReader::open(dir.path(), &spec, &["u"], &["y"]).unwrap_err();
    has(&e, "is a folder");
    let e = LogReader::open(&dir.path().join("none.csv"), &spec, &["u"], &["y"]).unwrap_err();
    has(&e, "no such file");
    assert_eq!((e.line, e.column), (0, 0));
    #[cfg(unix)]
    {
        let fifo = dir.path().join("fifo");
        let ok = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .map(|s| s.success());
        if ok.unwrap_or(false) {
            // No writer: the open must not hang, and the log reads as empty.
            let (tx, rx) = std::sync::mpsc::channel();
            let f = fifo.clone();
            std::thread::spawn(move || {
                let r = LogReader::open(&f, &LogSpec::default(), &["u"], &["y"]).map(drop);
                let _ = tx.send(r);
            });
            let r = rx
                .recv_timeout(std::time::Duration::from_secs(10))
                .expect("open of a FIFO without writer hangs");
            has(&r.unwrap_err(), "the file is empty");
        }
    }
}

#[test]
fn errors_render_on_a_terminal() {
    let e = error("t,u,y\n0,1,2\n0.1,abc,3\n", 3, 5);
    let shown = format!("{:?}", gpebo::diagnostics::to_report(&e));
    assert!(
        shown.contains("abc") && shown.contains("log.csv:3:5"),
        "{shown}"
    );
    assert_eq!(e.one_line(), "log.csv:3:5: `abc` in column `u` is not a number (at `abc`); a cell holds one number such as `0.25` or `-1.5e-3`");
}

// ---------------------------------------------------------------------------------------
// Writing and the round trip
// ---------------------------------------------------------------------------------------

#[test]
fn round_trip_through_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.csv");
    let header = LogHeader::new(&["u1", "u2"], &["y"]).with_extra(&["x1_true", "x2_true"]);
    let mut expect = Vec::new();
    let mut t = 0.0f64;
    for k in 0..1000 {
        let u = vec![(k as f64 * 0.37).sin() * 1e-7, 1.0 / (k as f64 + 3.0)];
        let y = vec![(k as f64).sqrt() * 1e300 / 7.0];
        expect.push((t, u, y));
        t += 0.001 * (1.0 + 0.3 * (k as f64).cos());
    }
    write_log(&path, Overwrite::Refuse, &header, |w| {
        for (t, u, y) in &expect {
            w.row(*t, u, y, &[f64::MIN_POSITIVE, -0.0])?;
        }
        assert_eq!(w.rows(), 1000);
        Ok(())
    })
    .unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.starts_with("t,u1,u2,y,x1_true,x2_true\n0,"),
        "{}",
        &text[..40]
    );
    let mut r = LogReader::open(&path, &LogSpec::default(), &["u1", "u2"], &["y"]).unwrap();
    assert_eq!(r.ignored(), ["x1_true", "x2_true"]);
    let (mut u, mut y) = ([0.0; 2], [0.0]);
    for (t, eu, ey) in &expect {
        assert_eq!(r.next_into(&mut u, &mut y).unwrap(), Some(*t));
        assert_eq!((&u[..], &y[..]), (&eu[..], &ey[..]), "bit-exact round trip");
    }
    assert_eq!(r.next_into(&mut u, &mut y).unwrap(), None);
    // Refuse: an existing file is kept.
    assert!(write_log(&path, Overwrite::Refuse, &header, |_| Ok(())).is_err());
}

#[test]
fn a_failed_write_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.csv");
    let header = LogHeader::new(&["u"], &["y"]);
    let r = write_log(&path, Overwrite::Replace, &header, |w| {
        w.row(0.0, &[1.0], &[2.0], &[])?;
        w.row(0.1, &[1.0], &[], &[])
    });
    assert!(r.is_err());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "no file, no temporary left"
    );
}

#[test]
fn writer_quotes_names_and_spells_non_finite_values() {
    let header = LogHeader::new(&["u"], &["a,b"]).with_time("time");
    let mut w = LogWriter::new(Vec::new(), &header).unwrap();
    w.row(1.0, &[f64::NAN], &[f64::NEG_INFINITY], &[]).unwrap();
    w.row(2.5, &[1e-300], &[f64::INFINITY], &[]).unwrap();
    let text = String::from_utf8(w.finish().unwrap()).unwrap();
    assert_eq!(text, "time,u,\"a,b\"\n1,NaN,-inf\n2.5,1e-300,inf\n");
}

// ---------------------------------------------------------------------------------------
// Between samples
// ---------------------------------------------------------------------------------------

#[test]
fn zero_order_hold_and_linear() {
    let (u0, y0, u1, y1) = ([1.0, -2.0], [10.0], [3.0, 2.0], [20.0]);
    let zoh = Segment::new(Interp::default(), 1.0, &u0, &y0, 3.0, &u1, &y1);
    let lin = Segment::new(Interp::Linear, 1.0, &u0, &y0, 3.0, &u1, &y1);
    let (mut u, mut y) = ([0.0; 2], [0.0]);
    for t in [1.0, 1.5, 2.0, 2.999, 3.0] {
        zoh.u_at(t, &mut u);
        zoh.y_at(t, &mut y);
        assert_eq!((u, y), (u0, y0), "ZOH holds the value at t_k, t = {t}");
    }
    lin.u_at(2.0, &mut u);
    lin.y_at(1.5, &mut y);
    assert_eq!((u, y), ([2.0, 0.0], [12.5]));
    lin.u_at(1.0, &mut u);
    assert_eq!(u, u0);
    lin.u_at(3.0, &mut u);
    assert_eq!(u, u1, "exact at the end");
    // Outside the interval: clamped.
    lin.y_at(5.0, &mut y);
    assert_eq!(y, y1);
    lin.y_at(-5.0, &mut y);
    assert_eq!(y, y0);
    // A degenerate interval gives the first value.
    let mut o = [0.0];
    Interp::Linear.eval(1.0, &[4.0], 1.0, &[5.0], 1.0, &mut o);
    assert_eq!(o, [4.0]);
}

#[test]
fn interp_names() {
    assert_eq!("zoh".parse::<Interp>().unwrap(), Interp::ZeroOrderHold);
    assert_eq!("Linear".parse::<Interp>().unwrap(), Interp::Linear);
    let e = "cubic".parse::<Interp>().unwrap_err();
    assert!(e.to_string().contains("`cubic`"));
    assert_eq!(Interp::Linear.to_string(), "linear");
}

#[test]
fn linear_is_second_order_and_zoh_first_order() {
    // Sampling sin t with step h: the largest error between samples is O(h) for ZOH and
    // O(h²) for linear interpolation.
    let err = |interp: Interp, h: f64| {
        let mut worst: f64 = 0.0;
        let mut t0 = 0.0;
        while t0 < 3.0 {
            let t1 = t0 + h;
            let (a, b) = ([f64::sin(t0)], [f64::sin(t1)]);
            let s = Segment::new(interp, t0, &a, &a, t1, &b, &b);
            for j in 0..10 {
                let t = t0 + h * j as f64 / 10.0;
                let mut o = [0.0];
                s.y_at(t, &mut o);
                worst = worst.max((o[0] - t.sin()).abs());
            }
            t0 = t1;
        }
        worst
    };
    let zoh = err(Interp::ZeroOrderHold, 0.01) / err(Interp::ZeroOrderHold, 0.005);
    let lin = err(Interp::Linear, 0.01) / err(Interp::Linear, 0.005);
    assert!((1.8..2.2).contains(&zoh), "{zoh}");
    assert!((3.6..4.4).contains(&lin), "{lin}");
}

// ---------------------------------------------------------------------------------------
// Never a panic
// ---------------------------------------------------------------------------------------

fn drain(bytes: &[u8], spec: &LogSpec) {
    if let Ok(mut r) = LogReader::from_reader("fuzz", bytes, spec, &["u"], &["y", "z"]) {
        let (mut u, mut y) = ([0.0], [0.0; 2]);
        for _ in 0..10_000 {
            match r.next_into(&mut u, &mut y) {
                Ok(Some(_)) => assert!(u[0].is_finite() && y.iter().all(|v| v.is_finite())),
                Ok(None) => break,
                Err(e) => {
                    // Every error renders.
                    let _ = e.one_line();
                    let _ = format!("{:?}", gpebo::diagnostics::to_report(&e));
                    break;
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        drain(&bytes, &LogSpec::default());
    }

    #[test]
    fn near_csv_never_panics(
        body in proptest::collection::vec(
            prop_oneof![
                Just("t".to_string()), Just("u".to_string()), Just("y".to_string()), Just("z".to_string()),
                Just(",".to_string()), Just(";".to_string()), Just("\t".to_string()), Just("\n".to_string()),
                Just("\r\n".to_string()), Just("\"".to_string()), Just(" ".to_string()), Just("#".to_string()),
                Just("1e999".to_string()), Just("nan".to_string()), Just("é".to_string()), Just("\u{feff}".to_string()),
                "-?[0-9]{1,3}(\\.[0-9]{0,3})?(e-?[0-9])?",
            ],
            0..80,
        ),
        allow in any::<bool>(),
    ) {
        let text = format!("t,u,y,z\n{}", body.concat());
        drain(text.as_bytes(), &LogSpec::default().with_allow_gaps(allow));
        drain(body.concat().as_bytes(), &LogSpec::default().with_delimiter(b';'));
    }
}

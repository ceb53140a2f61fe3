//! Runs every command of docs/guide.md in a scratch directory (after writing the files the
//! guide writes) and checks that each output line the guide shows appears in gpebo's output,
//! and the exit code (0 unless the command line says `# exit N`). `...` in a shown line
//! stands for any text (digits at roundoff level, wall times).

use assert_cmd::Command;

#[test]
fn every_command_of_the_guide_works_as_shown() {
    let guide = std::fs::read_to_string("docs/guide.md").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut lines = guide.lines().peekable();
    let mut commands = 0;
    while let Some(line) = lines.next() {
        if let Some(name) = line.strip_prefix("```toml file=") {
            let mut body = String::new();
            for l in lines.by_ref() {
                if l.starts_with("```") {
                    break;
                }
                body.push_str(l);
                body.push('\n');
            }
            std::fs::write(dir.path().join(name.trim()), body).unwrap();
        } else if line.starts_with("```console") {
            let mut block: Vec<&str> = Vec::new();
            for l in lines.by_ref() {
                if l.starts_with("```") {
                    break;
                }
                block.push(l);
            }
            let mut i = 0;
            while i < block.len() {
                let cmd = block[i].strip_prefix("$ gpebo ").unwrap_or_else(|| {
                    panic!("a console block starts with a command: {}", block[i])
                });
                let (cmd, expected_code) = match cmd.split_once("# exit ") {
                    Some((c, code)) => (c.trim(), code.trim().parse::<i32>().unwrap()),
                    None => (cmd.trim(), 0),
                };
                i += 1;
                let mut expected = Vec::new();
                while i < block.len() && !block[i].starts_with("$ ") {
                    expected.push(block[i].trim());
                    i += 1;
                }
                let out = Command::cargo_bin("gpebo")
                    .unwrap()
                    .current_dir(dir.path())
                    .args(cmd.split_whitespace())
                    .output()
                    .unwrap();
                let text = format!(
                    "{}{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
                assert_eq!(
                    out.status.code(),
                    Some(expected_code),
                    "gpebo {cmd}:\n{text}"
                );
                for e in expected.iter().filter(|e| !e.is_empty()) {
                    assert!(
                        text.lines().any(|l| matches_line(l, e)),
                        "gpebo {cmd}: the guide shows\n  {e}\nbut gpebo printed\n{text}"
                    );
                }
                commands += 1;
            }
        }
    }
    assert!(commands >= 6, "the guide runs {commands} commands");
}

/// True when `line` contains the parts of `expected` separated by `...`, in order.
fn matches_line(line: &str, expected: &str) -> bool {
    let mut rest = line;
    for part in expected
        .split("...")
        .map(str::trim)
        .filter(|p| !p.is_empty())
    {
        match rest.find(part) {
            Some(i) => rest = &rest[i + part.len()..],
            None => return false,
        }
    }
    true
}

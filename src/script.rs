//! Scripted input: a timeline of key presses and mouse drags that stands in for the user.
//!
//! Input: a text file, one event a line. Output: an [`InputFrame`] per frame from a
//! [`ScriptPlayer`], the same every run (the window steps scripted runs with a fixed dt, so
//! the frames they record are the same bytes each run). The format:
//!
//! ```text
//! # `#` starts a comment; blank lines are ignored.
//! frame 0 key W down          # WHEN ACTION; frames count from 0
//! +30 key W up                # +N: N frames after the previous event
//! frame 40 key Left tap       # tap: down for this frame, up the next
//! frame 50 mouse drag 120 0   # drag with the left button by DX DY pixels in this frame,
//! +10 mouse drag 0 -40 over 20  # ... or spread evenly over N frames
//! frame 90 end                # stop before frame 90 (default: after the last event's frames)
//! ```
//!
//! Key names are those of [`Key::name`] (case-insensitive): letters, digits, `Up`, `Down`,
//! `Left`, `Right`, `Shift`, `PageUp`, `PageDown`, `Home`, `Tab`, `Minus`, `Equal`, `F1`, `Esc`.
//! Events of one frame apply in file order. Errors name file:line:column.

use crate::error::{Error, Result};
use crate::walk::{InputFrame, Key};
use glam::DVec2;
use std::path::{Path, PathBuf};

/// Most frames a script may span (a day at 30 fps, far beyond any demo).
pub const MAX_FRAME: u64 = 30 * 86_400;

/// What happens at a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    KeyDown(Key),
    KeyUp(Key),
    /// Down for one frame, up the next.
    KeyTap(Key),
    /// A left-button drag of `delta` pixels in all, spread evenly over `frames` frames.
    Drag {
        delta: DVec2,
        frames: u64,
    },
    /// Stop before this frame.
    End,
}

/// One line of a script.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Event {
    pub frame: u64,
    pub action: Action,
}

/// A parsed script: events in frame order.
#[derive(Clone, Debug, PartialEq)]
pub struct Script {
    pub path: PathBuf,
    pub events: Vec<Event>,
}

impl Script {
    /// Reads and parses a script file.
    pub fn load(path: &Path) -> Result<Script> {
        let text = crate::scene::read_text(path)?;
        Script::parse(path, &text)
    }

    /// Parses script text; `path` names the file in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Script> {
        let mut events = Vec::new();
        let mut last = 0u64;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("");
            let mut toks = Tokens { path, line: i + 1, text: line, rest: tokens(line), end_col: 1 };
            if toks.rest.is_empty() {
                continue;
            }
            let frame = toks.when(last)?;
            let action = toks.action()?;
            toks.finish()?;
            last = frame;
            events.push(Event { frame, action });
        }
        Ok(Script { path: path.to_path_buf(), events })
    }

    /// Frames the script runs: up to its `end`, or until its last event has played out.
    pub fn length(&self) -> u64 {
        if let Some(e) = self.events.iter().find(|e| e.action == Action::End) {
            return e.frame;
        }
        self.events
            .iter()
            .map(|e| {
                e.frame
                    + match e.action {
                        Action::KeyTap(_) => 2,
                        Action::Drag { frames, .. } => frames,
                        _ => 1,
                    }
            })
            .max()
            .unwrap_or(0)
    }
}

/// Splits a line into (1-based column, token).
fn tokens(line: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = None;
    for (col, (i, ch)) in line.char_indices().enumerate() {
        match (ch.is_whitespace(), start) {
            (false, None) => start = Some((col, i)),
            (true, Some((c, s))) => {
                out.push((c + 1, &line[s..i]));
                start = None;
            }
            _ => {}
        }
    }
    if let Some((c, s)) = start {
        out.push((c + 1, &line[s..]));
    }
    out.reverse();
    out
}

/// The tokens of one line, consumed from the front.
struct Tokens<'a> {
    path: &'a Path,
    line: usize,
    text: &'a str,
    /// Remaining tokens, last first.
    rest: Vec<(usize, &'a str)>,
    /// Column just past the last token taken, for "expected ... at end of line".
    end_col: usize,
}

impl<'a> Tokens<'a> {
    fn err(&self, column: usize, message: String) -> Error {
        Error::Parse { path: self.path.to_path_buf(), line: self.line, column, message }
    }

    fn next(&mut self, expected: &str) -> Result<(usize, &'a str)> {
        match self.rest.pop() {
            Some((c, t)) => {
                self.end_col = c + t.chars().count();
                Ok((c, t))
            }
            None => {
                let col = self.text.trim_end().chars().count() + 1;
                Err(self.err(col.max(self.end_col), format!("expected {expected} at the end of the line")))
            }
        }
    }

    fn number<T: std::str::FromStr>(&mut self, what: &str) -> Result<(usize, T)> {
        let (c, t) = self.next(what)?;
        t.parse().map(|v| (c, v)).map_err(|_| self.err(c, format!("expected {what}, found `{t}`")))
    }

    fn frame_number(&mut self, what: &str) -> Result<(usize, u64)> {
        let (c, n) = self.number::<u64>(what)?;
        if n > MAX_FRAME {
            return Err(self.err(c, format!("{n} frames is more than the {MAX_FRAME} a script may span")));
        }
        Ok((c, n))
    }

    /// `frame N` or `+N`.
    fn when(&mut self, last: u64) -> Result<u64> {
        let (c, t) = self.next("`frame N` or `+N`")?;
        if let Some(rel) = t.strip_prefix('+') {
            let n: u64 =
                rel.parse().map_err(|_| self.err(c, format!("expected +N (a whole number of frames), found `{t}`")))?;
            match last.checked_add(n).filter(|&f| f <= MAX_FRAME) {
                Some(f) => Ok(f),
                None => Err(self.err(c, format!("+{n} goes beyond the {MAX_FRAME} frames a script may span"))),
            }
        } else if t.eq_ignore_ascii_case("frame") {
            let (c, f) = self.frame_number("a frame number (0, 1, 2, ...)")?;
            if f < last {
                return Err(self.err(c, format!("frame {f} comes before the previous event's frame {last}")));
            }
            Ok(f)
        } else {
            Err(self.err(c, format!("expected `frame N` or `+N` to start the line, found `{t}`")))
        }
    }

    fn action(&mut self) -> Result<Action> {
        let (c, t) = self.next("an action: `key`, `mouse` or `end`")?;
        match t.to_ascii_lowercase().as_str() {
            "key" => {
                let (kc, name) = self.next("a key name (W, Left, Shift, ...)")?;
                let key = Key::from_name(name).ok_or_else(|| {
                    let names: Vec<&str> = Key::ALL.iter().map(|k| k.name()).collect();
                    self.err(kc, format!("unknown key `{name}`; expected one of: {}", names.join(", ")))
                })?;
                let (dc, how) = self.next("`down`, `up` or `tap`")?;
                match how.to_ascii_lowercase().as_str() {
                    "down" => Ok(Action::KeyDown(key)),
                    "up" => Ok(Action::KeyUp(key)),
                    "tap" => Ok(Action::KeyTap(key)),
                    _ => Err(self.err(dc, format!("expected `down`, `up` or `tap`, found `{how}`"))),
                }
            }
            "mouse" => {
                let (mc, what) = self.next("`drag`")?;
                if !what.eq_ignore_ascii_case("drag") {
                    return Err(self.err(mc, format!("expected `drag`, found `{what}`")));
                }
                let (xc, dx) = self.number::<f64>("DX (pixels)")?;
                let (yc, dy) = self.number::<f64>("DY (pixels)")?;
                for (col, v) in [(xc, dx), (yc, dy)] {
                    if !(v.is_finite() && v.abs() <= 1e6) {
                        return Err(
                            self.err(col, format!("a drag must be a finite number of pixels within ±1e6, got {v}"))
                        );
                    }
                }
                let mut frames = 1;
                if let Some(&(oc, o)) = self.rest.last() {
                    if !o.eq_ignore_ascii_case("over") {
                        return Err(self.err(oc, format!("expected `over N` or the end of the line, found `{o}`")));
                    }
                    self.next("over")?;
                    let (nc, n) = self.frame_number("N (frames to spread the drag over)")?;
                    if n == 0 {
                        return Err(self.err(nc, "a drag lasts at least 1 frame".into()));
                    }
                    frames = n;
                }
                Ok(Action::Drag { delta: DVec2::new(dx, dy), frames })
            }
            "end" => Ok(Action::End),
            _ => Err(self.err(c, format!("expected an action `key`, `mouse` or `end`, found `{t}`"))),
        }
    }

    fn finish(&mut self) -> Result<()> {
        match self.rest.pop() {
            Some((c, t)) => Err(self.err(c, format!("unexpected `{t}` after the action"))),
            None => Ok(()),
        }
    }
}

/// Plays a script frame by frame.
#[derive(Clone, Debug)]
pub struct ScriptPlayer {
    script: Script,
    frame: u64,
    next: usize,
    held: Vec<Key>,
    /// Keys tapped last frame, to release now.
    release: Vec<Key>,
    /// Drags in progress: per-frame delta, frames left.
    drags: Vec<(DVec2, u64)>,
}

impl ScriptPlayer {
    pub fn new(script: Script) -> ScriptPlayer {
        ScriptPlayer { script, frame: 0, next: 0, held: Vec::new(), release: Vec::new(), drags: Vec::new() }
    }

    /// The frame the next call to [`ScriptPlayer::next_frame`] produces.
    pub fn frame(&self) -> u64 {
        self.frame
    }

    /// Frames the script runs (see [`Script::length`]).
    pub fn length(&self) -> u64 {
        self.script.length()
    }

    /// The input of the next frame. Past the script's end it goes on with the keys still held.
    pub fn next_frame(&mut self) -> InputFrame {
        let mut input = InputFrame::default();
        for k in std::mem::take(&mut self.release) {
            self.held.retain(|&h| h != k);
        }
        while let Some(e) = self.script.events.get(self.next).filter(|e| e.frame <= self.frame) {
            match e.action {
                Action::KeyDown(k) | Action::KeyTap(k) => {
                    if !self.held.contains(&k) {
                        self.held.push(k);
                        input.pressed.push(k);
                    }
                    if matches!(e.action, Action::KeyTap(_)) {
                        self.release.push(k);
                    }
                }
                Action::KeyUp(k) => self.held.retain(|&h| h != k),
                Action::Drag { delta, frames } => self.drags.push((delta / frames as f64, frames)),
                Action::End => {}
            }
            self.next += 1;
        }
        for (d, left) in &mut self.drags {
            input.drag += *d;
            *left -= 1;
        }
        self.drags.retain(|&(_, left)| left > 0);
        input.down = self.held.clone();
        self.frame += 1;
        input
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Script> {
        Script::parse(Path::new("t.script"), text)
    }

    fn parse_err(text: &str) -> (usize, usize, String) {
        match parse(text) {
            Err(Error::Parse { line, column, message, .. }) => (line, column, message),
            other => panic!("expected a parse error for {text:?}, got {other:?}"),
        }
    }

    #[test]
    fn parses_the_documented_example() {
        let s = parse(
            "# a walk\n\nframe 0 key W down\n+30 key W up   # release\nframe 40 key left TAP\n\
             frame 50 mouse drag 120 0\n+10 mouse drag 0 -40 over 20\nframe 90 end\n",
        )
        .unwrap();
        let a: Vec<(u64, Action)> = s.events.iter().map(|e| (e.frame, e.action)).collect();
        assert_eq!(
            a,
            vec![
                (0, Action::KeyDown(Key::W)),
                (30, Action::KeyUp(Key::W)),
                (40, Action::KeyTap(Key::Left)),
                (50, Action::Drag { delta: DVec2::new(120.0, 0.0), frames: 1 }),
                (60, Action::Drag { delta: DVec2::new(0.0, -40.0), frames: 20 }),
                (90, Action::End),
            ]
        );
        assert_eq!(s.length(), 90);
        assert_eq!(parse("frame 5 key W tap\nframe 3 mouse drag 1 1 over 9\n").map(|s| s.length()).ok(), None);
        assert_eq!(parse("frame 5 key W tap\nframe 6 mouse drag 1 1 over 9\n").unwrap().length(), 15);
        assert_eq!(parse("").unwrap().length(), 0);
    }

    #[test]
    fn bad_lines_name_line_and_column() {
        assert_eq!(parse_err("frame 0 key W down\nframe x key W up\n").0, 2);
        let (l, c, m) = parse_err("frame 0 key Wx down");
        assert_eq!((l, c), (1, 13));
        assert!(m.contains("unknown key `Wx`") && m.contains("Left"), "{m}");
        let (_, c, m) = parse_err("frame 0 key W sideways");
        assert_eq!(c, 15);
        assert!(m.contains("`down`, `up` or `tap`"), "{m}");
        let (_, c, m) = parse_err("frame 0 key W");
        assert_eq!(c, 14);
        assert!(m.contains("at the end of the line"), "{m}");
        let (_, _, m) = parse_err("frame 10 end\nframe 9 end");
        assert!(m.contains("before the previous"), "{m}");
        let (_, c, _) = parse_err("  jump 3 key W down");
        assert_eq!(c, 3);
        let (_, c, m) = parse_err("frame 1 mouse drag 1 nan");
        assert_eq!(c, 22);
        assert!(m.contains("finite"), "{m}");
        let (_, _, m) = parse_err("frame 1 mouse drag 1 2 over 0");
        assert!(m.contains("at least 1"), "{m}");
        let (_, c, m) = parse_err("frame 1 mouse drag 1 2 under 3");
        assert_eq!(c, 24);
        assert!(m.contains("over N"), "{m}");
        let (_, c, m) = parse_err("frame 1 end now");
        assert_eq!(c, 13);
        assert!(m.contains("unexpected `now`"), "{m}");
        assert!(parse_err("frame 99999999999999999999999 end").2.contains("frame number"));
        assert!(parse_err(&format!("frame {} end", MAX_FRAME + 1)).2.contains("more than"));
        assert!(parse_err(&format!("frame {MAX_FRAME} end\n+1 end")).2.contains("beyond"));
        assert!(parse_err("+-3 end").2.contains("+N"));
        assert!(parse_err("frame 1 jump").2.contains("`key`, `mouse` or `end`"));
        assert!(parse_err("frame 1 mouse click").2.contains("`drag`"));
        // The error's text is file:line:column: message, and bad input exits with status 2.
        let e = parse("frame 0 key W down\n\n  frame 2 key W hold\n").unwrap_err();
        assert_eq!(e.to_string(), "t.script:3:17: expected `down`, `up` or `tap`, found `hold`");
        assert_eq!(e.exit_code(), 2);
    }

    #[test]
    fn player_holds_taps_and_spreads_drags() {
        let s = parse("frame 1 key W down\nframe 2 key M tap\nframe 3 key W up\nframe 3 mouse drag 30 -9 over 3\n")
            .unwrap();
        let mut p = ScriptPlayer::new(s);
        let frames: Vec<InputFrame> = (0..7).map(|_| p.next_frame()).collect();
        assert_eq!(frames[0], InputFrame::default());
        assert_eq!((frames[1].down.clone(), frames[1].pressed.clone()), (vec![Key::W], vec![Key::W]));
        assert_eq!((frames[2].down.clone(), frames[2].pressed.clone()), (vec![Key::W, Key::M], vec![Key::M]));
        assert!(frames[3].down.is_empty() && frames[3].pressed.is_empty());
        for f in &frames[3..6] {
            assert_eq!(f.drag, DVec2::new(10.0, -3.0));
        }
        assert_eq!(frames[6], InputFrame::default());
        assert_eq!(p.frame(), 7);
        assert_eq!(p.length(), 6);
    }

    #[test]
    fn committed_scripts_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/scripts");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "script") {
                Script::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n > 0, "no scripts in {}", dir.display());
    }
}

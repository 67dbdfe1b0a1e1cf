//! The fleet view in a terminal: the table redrawn in place every refresh, until `q`, Esc or
//! Ctrl-C (or SIGTERM); `ratatui` on `crossterm`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Paragraph};

use crate::fleet::shell::Watcher;
use crate::fleet::table::{HEADER, line};
use crate::rt;

/// Why the terminal view failed.
#[derive(Debug, thiserror::Error)]
#[error("the terminal: {0}")]
pub struct TuiError(#[from] std::io::Error);

/// Run the terminal view, refreshing every `every`.
pub fn run(watcher: &mut Watcher, every: Duration, stop: &AtomicBool) -> Result<(), TuiError> {
    let mut terminal = ratatui::init();
    let result = (|| -> Result<(), TuiError> {
        while !stop.load(Ordering::Relaxed) {
            watcher.pump(Duration::from_millis(50));
            let rows = watcher.fleet().rows(rt::now_ns());
            terminal.draw(|f| {
                let [top, body] =
                    Layout::vertical([Constraint::Length(1), Constraint::Min(1)]).areas(f.area());
                f.render_widget(
                    Paragraph::new(format!("ehactl fleet: {} rig(s)   q: quit", rows.len()))
                        .style(Style::new().add_modifier(Modifier::BOLD)),
                    top,
                );
                let mut lines = vec![Line::styled(
                    HEADER,
                    Style::new().add_modifier(Modifier::UNDERLINED),
                )];
                for r in &rows {
                    let style = match r.link {
                        "live" => Style::new(),
                        _ => Style::new().add_modifier(Modifier::DIM),
                    };
                    lines.push(Line::styled(line(r), style));
                }
                f.render_widget(Paragraph::new(lines).block(Block::new()), body);
            })?;
            if event::poll(every)?
                && let Event::Key(k) = event::read()?
            {
                let ctrl_c =
                    k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if k.kind == KeyEventKind::Press
                    && (ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc))
                {
                    break;
                }
            }
        }
        Ok(())
    })();
    ratatui::restore();
    result
}

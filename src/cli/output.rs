//! Where a batch command writes: stdout, or a file that appears only when the run has
//! succeeded. The answer is written to a temporary file beside the destination (same directory,
//! so the rename cannot cross file systems) and renamed onto it at the end; a run that fails
//! leaves the destination as it was and removes the temporary file.

use std::io::{BufWriter, Write};
use std::path::Path;

use super::Failure;

enum Target {
    Stdout(BufWriter<std::io::StdoutLock<'static>>),
    File {
        writer: BufWriter<tempfile::NamedTempFile>,
        dest: String,
    },
}

/// An answer being written to `--output`.
pub struct Output {
    target: Target,
    name: String,
}

impl Output {
    /// `-` is stdout; anything else a file, replaced only by [`Output::finish`].
    pub fn open(output: &str) -> Result<Self, Failure> {
        let target = if output == "-" {
            Target::Stdout(BufWriter::with_capacity(1 << 16, std::io::stdout().lock()))
        } else {
            let dest = Path::new(output);
            let dir = match dest.parent() {
                Some(p) if !p.as_os_str().is_empty() => p,
                _ => Path::new("."),
            };
            let tmp = tempfile::Builder::new()
                .prefix(".magtensor-")
                .suffix(".part")
                .tempfile_in(dir)
                .map_err(|e| Failure::io(output, e))?;
            keep_permissions(dest, tmp.path());
            Target::File {
                writer: BufWriter::with_capacity(1 << 16, tmp),
                dest: output.to_string(),
            }
        };
        Ok(Self {
            target,
            name: output.to_string(),
        })
    }

    pub fn is_stdout(&self) -> bool {
        matches!(self.target, Target::Stdout(_))
    }

    /// The whole answer is written: flush it, and move a file into place.
    pub fn finish(self) -> Result<(), Failure> {
        let name = self.name;
        match self.target {
            Target::Stdout(mut w) => w.flush().map_err(|e| Failure::io(&name, e)),
            Target::File { writer, dest } => {
                let tmp = writer
                    .into_inner()
                    .map_err(|e| Failure::io(&name, e.error()))?;
                tmp.as_file()
                    .sync_all()
                    .map_err(|e| Failure::io(&name, e))?;
                tmp.persist(&dest)
                    .map(|_| ())
                    .map_err(|e| Failure::io(&name, e.error))
            }
        }
    }

    /// A write error, named by the output.
    pub fn error(&self, e: impl std::fmt::Display) -> Failure {
        Failure::io(&self.name, e)
    }
}

impl Write for Output {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.target {
            Target::Stdout(w) => w.write(buf),
            Target::File { writer, .. } => writer.write(buf),
        }
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        match &mut self.target {
            Target::Stdout(w) => w.write_all(buf),
            Target::File { writer, .. } => writer.write_all(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.target {
            Target::Stdout(w) => w.flush(),
            Target::File { writer, .. } => writer.flush(),
        }
    }
}

/// A temporary file is created readable by its owner only: give it the permissions of the file
/// it replaces, or of a new file (0644) when there is none.
fn keep_permissions(dest: &Path, tmp: &Path) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let perms = std::fs::metadata(dest)
            .map(|m| m.permissions())
            .unwrap_or_else(|_| std::fs::Permissions::from_mode(0o644));
        let _ = std::fs::set_permissions(tmp, perms);
    }
    #[cfg(not(unix))]
    {
        let _ = (dest, tmp);
    }
}

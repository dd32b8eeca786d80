//! Errors at a place in the pipeline file (file, line, column and a snippet), and the checks of
//! names and paths that report them.

use super::paths::label_of;
use super::{PipelineError, Place, SourcePath};
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;

pub(super) struct Ctx<'a> {
    pub(super) file: &'a Path,
    pub(super) text: &'a str,
    pub(super) dir: PathBuf,
    pub(super) project_root: PathBuf,
    pub(super) shared_root: Option<PathBuf>,
}

impl Ctx<'_> {
    pub(super) fn place(&self, span: &Range<usize>) -> Place {
        let (line, column) = line_col(self.text, span.start);
        Place { line, column }
    }

    pub(super) fn err(&self, span: Range<usize>, message: impl Into<String>) -> PipelineError {
        let (line, column) = line_col(self.text, span.start);
        PipelineError::At {
            file: self.file.to_path_buf(),
            line,
            column,
            message: message.into(),
            snippet: snippet(self.text, line, column),
        }
    }

    pub(super) fn path(&self, field: &str, p: &Spanned<String>) -> Result<SourcePath, PipelineError> {
        let raw = Path::new(p.get_ref());
        if raw.is_absolute() {
            return Err(self.err(
                p.span(),
                format!(
                    "{field}: expected a path relative to the pipeline file, found absolute path `{}`",
                    raw.display()
                ),
            ));
        }
        let joined = self.dir.join(raw);
        let canon = std::fs::canonicalize(&joined)
            .map_err(|e| self.err(p.span(), format!("{field}: file `{}` not found ({e})", joined.display())))?;
        if !canon.is_file() {
            return Err(self.err(p.span(), format!("{field}: `{}` is not a file", joined.display())));
        }
        label_of(&canon, &self.project_root, self.shared_root.as_deref())
            .map(|label| SourcePath { label, path: canon })
            .ok_or_else(|| {
                self.err(
                    p.span(),
                    format!(
                        "{field}: `{}` is outside the project ({}) and the shared assets folder ({}); refusing it",
                        p.get_ref(),
                        self.project_root.display(),
                        self.shared_root.as_deref().map(|s| s.display().to_string()).unwrap_or_else(|| "none".into())
                    ),
                )
            })
    }
}

pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

pub(super) fn snippet(text: &str, line: usize, column: usize) -> String {
    let l = text.lines().nth(line - 1).unwrap_or("");
    format!("  {line:>4} | {l}\n       | {}^", " ".repeat(column.saturating_sub(1)))
}

pub(super) fn check_name(ctx: &Ctx<'_>, what: &str, name: &str, span: Range<usize>) -> Result<(), PipelineError> {
    let ok = !name.is_empty()
        && !name.starts_with('.')
        && name.len() <= 100
        && name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
    if ok {
        Ok(())
    } else {
        Err(ctx.err(
            span,
            format!("{what} name `{name}`: expected up to 100 letters, digits, `_`, `-` or `.`, not starting with `.`"),
        ))
    }
}

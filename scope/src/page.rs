//! The page the scope serves: the template `resources/scope.html` with uPlot's script and
//! style (vendored into the FMU's resources by `cargo xtask package`) and the scope's
//! configuration inlined, one self-contained document that loads nothing else.

use std::path::{Path, PathBuf};

use serde::Serialize;

/// The template, in the FMU's resources.
pub const TEMPLATE: &str = "scope.html";
/// uPlot's script and style, vendored beside it.
pub const SCRIPT: &str = "uPlot.iife.min.js";
pub const STYLE: &str = "uPlot.min.css";

const STYLE_MARK: &str = "/*UPLOT_STYLE*/";
const SCRIPT_MARK: &str = "/*UPLOT_SCRIPT*/";
const CONFIG_MARK: &str = "/*SCOPE_CONFIG*/";

#[derive(Debug, thiserror::Error)]
pub enum PageError {
    #[error("resources/{name} of the Scope FMU cannot be read ({path}): {source}")]
    Missing {
        name: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("resources/{0} of the Scope FMU lacks its mark {1}")]
    NoMark(&'static str, &'static str),
    #[error("resources/{0} of the Scope FMU contains \"</\", which would end the element it is inlined into")]
    Unsafe(&'static str),
}

/// The files a page is made of.
#[derive(Debug, Clone)]
pub struct PageAssets {
    template: String,
    script: String,
    style: String,
}

/// One input as the page shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Channel {
    pub label: String,
    pub unit: String,
    /// The plot it is drawn in (1 to 8); 0 hides it.
    pub plot: u8,
}

/// What the page is told.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PageConfig {
    pub title: String,
    /// Seconds of simulated time the page keeps.
    pub history: f64,
    pub channels: Vec<Channel>,
}

impl PageAssets {
    /// Reads the template and uPlot's files from a `resources/` folder.
    pub fn load(resources: &Path) -> Result<Self, PageError> {
        let read = |name: &'static str| {
            let path = resources.join(name);
            std::fs::read_to_string(&path).map_err(|source| PageError::Missing {
                name,
                path,
                source,
            })
        };
        let assets = PageAssets {
            template: read(TEMPLATE)?,
            script: read(SCRIPT)?,
            style: read(STYLE)?,
        };
        for mark in [STYLE_MARK, SCRIPT_MARK, CONFIG_MARK] {
            if !assets.template.contains(mark) {
                return Err(PageError::NoMark(TEMPLATE, mark));
            }
        }
        for (name, text) in [(SCRIPT, &assets.script), (STYLE, &assets.style)] {
            if text.contains("</") {
                return Err(PageError::Unsafe(name));
            }
        }
        Ok(assets)
    }

    /// The page for a configuration. The configuration is JSON with every `<` escaped, so
    /// no label can close the script it sits in.
    pub fn page(&self, config: &PageConfig) -> String {
        let json = serde_json::to_string(config)
            .expect("a page configuration is plain data")
            .replace('<', "\\u003c");
        self.template
            .replacen(STYLE_MARK, &self.style, 1)
            .replacen(SCRIPT_MARK, &self.script, 1)
            .replacen(CONFIG_MARK, &json, 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assets(dir: &Path, template: &str, script: &str) {
        std::fs::write(dir.join(TEMPLATE), template).unwrap();
        std::fs::write(dir.join(SCRIPT), script).unwrap();
        std::fs::write(dir.join(STYLE), ".u{}").unwrap();
    }

    fn folder(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("scope-page-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn inlines_script_style_and_an_escaped_configuration() {
        let dir = folder("inline");
        assets(&dir, "<style>/*UPLOT_STYLE*/</style><script>/*UPLOT_SCRIPT*/</script><script>const C = /*SCOPE_CONFIG*/;</script>", "var uPlot=1;");
        let config = PageConfig {
            title: "a</script><b>".into(),
            history: 60.0,
            channels: vec![Channel {
                label: "r".into(),
                unit: "V".into(),
                plot: 1,
            }],
        };
        let page = PageAssets::load(&dir).unwrap().page(&config);
        assert!(
            page.starts_with("<style>.u{}</style><script>var uPlot=1;</script>"),
            "{page}"
        );
        let json = page
            .split("const C = ")
            .nth(1)
            .unwrap()
            .strip_suffix(";</script>")
            .unwrap();
        assert!(!json.contains('<'));
        let back: serde_json::Value = serde_json::from_str(json).unwrap();
        assert_eq!(back["title"], "a</script><b>");
        assert_eq!(back["channels"][0]["unit"], "V");
    }

    #[test]
    fn missing_or_unsafe_files_are_named() {
        let dir = folder("missing");
        let missing = PageAssets::load(&dir.join("nowhere"))
            .unwrap_err()
            .to_string();
        assert!(
            missing.starts_with("resources/scope.html of the Scope FMU cannot be read"),
            "{missing}"
        );
        assets(&dir, "/*UPLOT_STYLE*/ /*UPLOT_SCRIPT*/", "");
        assert_eq!(
            PageAssets::load(&dir).unwrap_err().to_string(),
            "resources/scope.html of the Scope FMU lacks its mark /*SCOPE_CONFIG*/"
        );
        assets(
            &dir,
            "/*UPLOT_STYLE*/ /*UPLOT_SCRIPT*/ /*SCOPE_CONFIG*/",
            "a='</script>'",
        );
        assert!(PageAssets::load(&dir)
            .unwrap_err()
            .to_string()
            .contains("uPlot.iife.min.js"));
    }
}

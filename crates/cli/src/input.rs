//! Input selection shared by subcommands: an index CSV or an FLSea root, and folders of files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use uwdepth_data::DatasetIndex;
use uwdepth_data::flsea::{Split, read_flsea};
use uwdepth_data::index::read_index_csv;

/// Which samples to process.
#[derive(Args, Debug, Clone)]
pub struct DatasetArgs {
    /// Index CSV (`rgb,depth,features` per line, no header, paths relative to the CSV).
    #[arg(long, value_name = "CSV", conflicts_with = "flsea")]
    pub dataset: Option<PathBuf>,
    /// FLSea root folder (`<root>/{canyons,red_sea}/<location>/<location>/imgs`, ...).
    #[arg(long, value_name = "DIR")]
    pub flsea: Option<PathBuf>,
    /// FLSea split: the paper's 10 training locations, its test locations (u_canyon, sub_pier), or all (default).
    // Checked in `check_split` too: clap drops a `requires` when an argument that conflicts with the required
    // one is present (here --dataset), so `--dataset X --split test` used to score every frame of X.
    #[arg(long, value_enum, requires = "flsea")]
    pub split: Option<SplitArg>,
}

/// `--split` values.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitArg {
    /// Training locations.
    Train,
    /// Test locations.
    Test,
    /// Every location.
    All,
}

impl SplitArg {
    /// The split's name on the command line (`train`, `test`, `all`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Test => "test",
            Self::All => "all",
        }
    }

    /// The data crate's split.
    pub fn split(self) -> Split {
        match self {
            Self::Train => Split::Train,
            Self::Test => Split::Test,
            Self::All => Split::All,
        }
    }
}

impl DatasetArgs {
    /// Reads the index and checks that every file exists (all missing files are reported together).
    pub fn load(&self) -> Result<DatasetIndex> {
        let index = self.load_unchecked()?;
        index.check_files_exist()?;
        Ok(index)
    }

    /// Reads the index without checking the files (for commands that report and skip bad samples one by one).
    pub fn load_unchecked(&self) -> Result<DatasetIndex> {
        self.check_split()?;
        let index = match (&self.dataset, &self.flsea) {
            (Some(csv), None) => read_index_csv(csv).with_context(|| format!("reading index {}", csv.display()))?,
            (None, Some(root)) => read_flsea(root, self.split().split())
                .with_context(|| format!("scanning FLSea root {}", root.display()))?,
            _ => bail!("give one of --dataset CSV or --flsea DIR"),
        };
        Ok(index)
    }

    /// An error when `--split` is given without `--flsea` (it would be ignored).
    pub fn check_split(&self) -> Result<()> {
        if self.split.is_some() && self.flsea.is_none() {
            bail!("--split selects FLSea locations and needs --flsea; an index CSV (--dataset) is used whole");
        }
        Ok(())
    }

    /// The FLSea split (all locations when `--split` is not given).
    pub fn split(&self) -> SplitArg {
        self.split.unwrap_or(SplitArg::All)
    }

    /// How the data set was given, for reports.
    pub fn describe(&self) -> String {
        match (&self.dataset, &self.flsea) {
            (Some(csv), _) => csv.display().to_string(),
            (_, Some(root)) => {
                format!("FLSea {} (split {})", root.display(), self.split().name())
            }
            _ => String::new(),
        }
    }
}

/// Fails when an option of a mode is given without the mode (`options`: each option's name and whether it was
/// given), instead of ignoring it. Needed beside clap's `requires`, which clap drops when an argument that conflicts
/// with the required one is present (`--dataset X --focal-px 5` passed, and --focal-px did nothing).
pub fn only_with(mode: &str, mode_given: bool, options: &[(&str, bool)]) -> Result<()> {
    match options.iter().find(|(_, given)| *given) {
        Some((name, _)) if !mode_given => bail!("{name} applies only with {mode}"),
        _ => Ok(()),
    }
}

/// Extensions of the images `read_rgb` reads.
pub const IMAGE_EXTENSIONS: [&str; 5] = ["tif", "tiff", "png", "jpg", "jpeg"];

/// Image files of a folder, sorted by name.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    files_with_extensions(dir, &IMAGE_EXTENSIONS)
}

/// The files of a folder whose extension (any case) is one of `extensions`, sorted by name.
pub fn files_with_extensions(dir: &Path, extensions: &[&str]) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let ext = p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
            p.is_file() && extensions.contains(&ext.as_str())
        })
        .collect();
    files.sort();
    Ok(files)
}

/// The file name of `path` without its extension (empty when it has none).
pub fn file_stem(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

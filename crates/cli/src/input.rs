//! Dataset selection shared by subcommands: an index CSV or an FLSea root.

use std::path::PathBuf;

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
    /// FLSea split: the paper's 10 training locations, its test locations (u_canyon, sub_pier), or all.
    #[arg(long, value_enum, default_value_t = SplitArg::All, requires = "flsea")]
    pub split: SplitArg,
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

impl DatasetArgs {
    /// Reads the index and checks that every file exists (all missing files are reported together).
    pub fn load(&self) -> Result<DatasetIndex> {
        let index = self.load_unchecked()?;
        index.check_files_exist()?;
        Ok(index)
    }

    /// Reads the index without checking the files (for commands that report and skip bad samples one by one).
    pub fn load_unchecked(&self) -> Result<DatasetIndex> {
        let index = match (&self.dataset, &self.flsea) {
            (Some(csv), None) => read_index_csv(csv).with_context(|| format!("reading index {}", csv.display()))?,
            (None, Some(root)) => {
                let split = match self.split {
                    SplitArg::Train => Split::Train,
                    SplitArg::Test => Split::Test,
                    SplitArg::All => Split::All,
                };
                read_flsea(root, split).with_context(|| format!("scanning FLSea root {}", root.display()))?
            }
            _ => bail!("give one of --dataset CSV or --flsea DIR"),
        };
        Ok(index)
    }

    /// How the data set was given, for reports.
    pub fn describe(&self) -> String {
        match (&self.dataset, &self.flsea) {
            (Some(csv), _) => csv.display().to_string(),
            (_, Some(root)) => {
                let split = match self.split {
                    SplitArg::Train => "train",
                    SplitArg::Test => "test",
                    SplitArg::All => "all",
                };
                format!("FLSea {} (split {split})", root.display())
            }
            _ => String::new(),
        }
    }
}

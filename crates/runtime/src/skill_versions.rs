//! Every skill version of a run, written next to its log with where it came from, and the way
//! back to any of them.
//!
//! Version files sit beside the log `DIR/STEM.rlog`: `DIR/STEM.skill-vN.rskill` (the skill file,
//! docs/skill-format.md) for each version `N`, and `DIR/STEM.skills.json`, rewritten (atomically)
//! on every change: each version's provenance ([`VersionRecord`]: which version it was derived
//! from, how, from which takes and corrections, and the acceptance check it passed) and the
//! history of what was offered to the supervisor when. The log's `SkillSwapped` events say from
//! which tick each version commanded the slave.
//!
//! [`SkillVersions::add`] records a version and offers it in the supervisor's [`SkillSlot`]
//! (the loop swaps it in at the next cycle boundary); [`SkillVersions::rollback`] offers an
//! earlier version again, under its own number. Nothing here runs in the loop.

use crate::executor::LearnedSkill;
use crate::supervisor::{SkillOffer, SkillSlot};
use crate::tick::SkillMethod;
use reprise_learn::{skill_file, Skill};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Where a version came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VersionRecord {
    /// Its number (1: the skill the run started with).
    pub version: u32,
    /// The version it was derived from.
    pub parent: Option<u32>,
    /// How: `loaded`, `re-register`, `re-learn`, or what the caller names.
    pub method: String,
    /// The takes and corrections it was made from (file names or log segments).
    pub inputs: Vec<String>,
    /// Free text: the transform found, the weights used, ...
    pub note: String,
    /// The acceptance check it passed (as JSON), when one was run.
    pub check: Option<serde_json::Value>,
    /// The skill file, relative to the log's directory.
    pub file: String,
}

/// One entry of the history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryEntry {
    /// `added`, `offered`, `rollback` or `refused`.
    pub action: String,
    /// The version concerned.
    pub version: u32,
    /// Why, for a refusal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Manifest {
    log: String,
    versions: Vec<VersionRecord>,
    history: Vec<HistoryEntry>,
}

/// A version could not be recorded or offered.
#[derive(Debug, thiserror::Error)]
pub enum VersionError {
    /// Writing a file failed.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The skill cannot be executed.
    #[error("skill version {version} cannot be executed: {reason}")]
    Unusable {
        /// The version.
        version: u32,
        /// Why.
        reason: String,
    },
    /// No such version.
    #[error("there is no skill version {0} (list them with the `skill` command)")]
    NoSuchVersion(u32),
}

struct Inner {
    manifest: Manifest,
    skills: Vec<Skill>,
}

/// The versions of one run.
pub struct SkillVersions {
    dir: PathBuf,
    stem: String,
    slot: Arc<SkillSlot>,
    inner: Mutex<Inner>,
}

impl std::fmt::Debug for SkillVersions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SkillVersions")
            .field("dir", &self.dir)
            .field("stem", &self.stem)
            .finish_non_exhaustive()
    }
}

impl SkillVersions {
    /// The versions of the run logged at `log_path`, starting with `initial` as version 1
    /// (written at once), offering later versions in `slot`.
    pub fn new(
        log_path: &Path,
        slot: Arc<SkillSlot>,
        initial: &Skill,
        inputs: Vec<String>,
    ) -> Result<Self, VersionError> {
        let dir = log_path.parent().map(Path::to_path_buf).unwrap_or_default();
        let stem = log_path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("run")
            .to_owned();
        let me = Self {
            dir,
            stem,
            slot,
            inner: Mutex::new(Inner {
                manifest: Manifest {
                    log: log_path
                        .file_name()
                        .and_then(|s| s.to_str())
                        .unwrap_or_default()
                        .to_owned(),
                    ..Manifest::default()
                },
                skills: Vec::new(),
            }),
        };
        me.record(initial.clone(), None, "loaded", inputs, String::new(), None)?;
        Ok(me)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The manifest `DIR/STEM.skills.json`.
    pub fn manifest_path(&self) -> PathBuf {
        self.dir.join(format!("{}.skills.json", self.stem))
    }

    fn write_manifest(&self, m: &Manifest) -> Result<(), VersionError> {
        let path = self.manifest_path();
        let err = |reason: String| VersionError::Write {
            path: path.clone(),
            reason,
        };
        let bytes = serde_json::to_vec_pretty(m).map_err(|e| err(e.to_string()))?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, bytes).map_err(|e| err(e.to_string()))?;
        std::fs::rename(&tmp, &path).map_err(|e| err(e.to_string()))
    }

    /// Writes `skill` as the next version and records it; returns its number.
    fn record(
        &self,
        skill: Skill,
        parent: Option<u32>,
        method: &str,
        inputs: Vec<String>,
        note: String,
        check: Option<serde_json::Value>,
    ) -> Result<u32, VersionError> {
        let mut g = self.lock();
        let version = g.skills.len() as u32 + 1;
        let file = format!("{}.skill-v{version}.rskill", self.stem);
        let path = self.dir.join(&file);
        skill_file::save(&skill, &path, skill_file::Format::Binary).map_err(|e| {
            VersionError::Write {
                path: path.clone(),
                reason: e.to_string(),
            }
        })?;
        g.manifest.versions.push(VersionRecord {
            version,
            parent,
            method: method.to_owned(),
            inputs,
            note,
            check,
            file,
        });
        g.manifest.history.push(HistoryEntry {
            action: "added".into(),
            version,
            reason: None,
        });
        g.skills.push(skill);
        self.write_manifest(&g.manifest)?;
        Ok(version)
    }

    /// Offers version `version` in the slot (building its executor here, outside the loop)
    /// and drops what the loop retired.
    fn offer(&self, version: u32, action: &str) -> Result<(), VersionError> {
        let mut g = self.lock();
        let skill = g
            .skills
            .get(version.saturating_sub(1) as usize)
            .ok_or(VersionError::NoSuchVersion(version))?;
        let primitive = LearnedSkill::new(skill).map_err(|e| VersionError::Unusable {
            version,
            reason: e.to_string(),
        })?;
        drop(self.slot.take_retired());
        let method = g
            .manifest
            .versions
            .get(version.saturating_sub(1) as usize)
            .map_or(SkillMethod::Unrecorded, |r| {
                SkillMethod::from_name(&r.method)
            });
        drop(self.slot.offer(SkillOffer {
            version,
            primitive: Box::new(primitive),
            method,
        }));
        g.manifest.history.push(HistoryEntry {
            action: action.into(),
            version,
            reason: None,
        });
        self.write_manifest(&g.manifest)
    }

    /// Records a new version derived from `parent` by `method` (with the acceptance check it
    /// passed) and offers it to the supervisor; returns its number.
    pub fn add(
        &self,
        skill: Skill,
        parent: u32,
        method: &str,
        inputs: Vec<String>,
        note: String,
        check: Option<serde_json::Value>,
    ) -> Result<u32, VersionError> {
        let v = self.record(skill, Some(parent), method, inputs, note, check)?;
        self.offer(v, "offered")?;
        Ok(v)
    }

    /// Records that a candidate derived from `parent` was refused, and why (no version is
    /// made of it).
    pub fn refused(&self, parent: u32, reason: String) -> Result<(), VersionError> {
        let mut g = self.lock();
        g.manifest.history.push(HistoryEntry {
            action: "refused".into(),
            version: parent,
            reason: Some(reason),
        });
        self.write_manifest(&g.manifest)
    }

    /// Offers version `version` again (it takes over at the next cycle boundary).
    pub fn rollback(&self, version: u32) -> Result<(), VersionError> {
        self.offer(version, "rollback")
    }

    /// Every version's record, oldest first.
    pub fn list(&self) -> Vec<VersionRecord> {
        self.lock().manifest.versions.clone()
    }

    /// The history of additions, offers, rollbacks and refusals.
    pub fn history(&self) -> Vec<HistoryEntry> {
        self.lock().manifest.history.clone()
    }

    /// Version `version`'s skill.
    pub fn skill(&self, version: u32) -> Option<Skill> {
        self.lock()
            .skills
            .get(version.saturating_sub(1) as usize)
            .cloned()
    }
}

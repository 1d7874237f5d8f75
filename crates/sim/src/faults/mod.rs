//! Faults and the errors no model has (`[faults]`, docs/faults.md): spurious points,
//! dropouts, an occluding tool, a workpiece that slips in its holder, a mis-mounted sensor,
//! capture-time jitter, and (configured here, made to happen by the plant: see
//! [`crate::elastic`]) elastic joints and a process force. [`FaultsConfig`] says what happens; [`Faults`] makes it happen
//! in the loop (with its own random stream, so a scenario without faults runs as before);
//! [`FaultLog`] follows what happened and what the estimator made of it, for the `faults`
//! section of `summary.json` and the `/events` of the MCAP.

mod config;
mod event;
mod inject;
mod report;

pub use config::{
    DropoutConfig, FaultsConfig, OcclusionConfig, OutlierConfig, PoseError, SLIP_RECOVERY,
    SlipConfig, TimingConfig,
};
pub use event::{Event, EventKind};
pub(crate) use inject::Faults;
pub(crate) use inject::cylinder;
pub(crate) use report::FaultLog;
pub use report::{DropoutReport, FaultReport, LossReport, SlipReport};

#[cfg(test)]
mod tests {
    use super::EventKind;

    #[test]
    fn event_names_are_the_serialised_kinds() {
        let kinds = [
            EventKind::DropoutBegan,
            EventKind::DropoutEnded { duration_s: 0.2 },
            EventKind::Slipped {
                translation_mm: 0.5,
                rotation_deg: 0.1,
            },
            EventKind::LockedOn,
            EventKind::LockLost {
                rejected: 2,
                failed: 1,
            },
            EventKind::SlipDetected,
        ];
        for kind in kinds {
            let value = serde_json::to_value(kind).unwrap();
            assert_eq!(value["kind"], kind.name());
            assert!(!kind.to_string().is_empty());
        }
        assert!(kinds[4].to_string().contains("3 registrations"));
    }
}

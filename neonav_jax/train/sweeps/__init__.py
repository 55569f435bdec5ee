"""The sweeps' trainer: many imitation runs as one vmapped program (`sweep`), their config
(`config`), evaluation (`evaluation`) and summary (`summary`)."""

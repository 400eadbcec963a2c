//! Alarms: the rules and their state machine ([`rules`], pure), the history and outbox in
//! SQLite ([`store`]), the notifier that delivers the outbox to webhooks and Alertmanager
//! ([`notify`]), and the engine thread that joins them to the monitor ([`engine`]).

pub mod engine;
pub mod notify;
pub mod rules;
pub mod store;

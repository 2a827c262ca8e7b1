//! # odip-agent: the ODIP agent

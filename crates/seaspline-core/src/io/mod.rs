//! Reading instrument logs: Teledyne RDI PD0 binary ensembles ([`pd0`]).

pub mod pd0;

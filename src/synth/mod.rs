//! synth: synthetic trials (under construction, see issue 4).

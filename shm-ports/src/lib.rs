//! shm-ports (under construction).

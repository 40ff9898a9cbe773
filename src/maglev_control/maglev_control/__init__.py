"""maglev_control."""

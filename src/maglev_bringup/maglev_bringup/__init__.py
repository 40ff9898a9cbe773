"""maglev_bringup."""

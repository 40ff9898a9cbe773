"""maglev_msgs_py."""

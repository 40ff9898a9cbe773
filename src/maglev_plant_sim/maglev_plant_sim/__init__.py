"""maglev_plant_sim."""

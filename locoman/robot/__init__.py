"""Robot descriptions (light: `description`) and their PlaCo/MuJoCo models (heavy: `models`)."""

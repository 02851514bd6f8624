"""Site 1 of the FCEV distributed test platform: drive cycle, driver, energy management, PEM fuel cell system and battery models, and the site-1 node."""

"""Looking at a run: map backdrops, car positions over time, the HTML viewer, GeoJSON export."""

"""Road networks for SUMO: building them from OpenStreetMap and snapping points onto them."""

"""The paper's domain: car, trip and charger states, the fleet and the charging stations."""

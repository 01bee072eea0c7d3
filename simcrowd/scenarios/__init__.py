"""Shipped scenario and study files (data only), found by name through simcrowd.simulation.scenario."""

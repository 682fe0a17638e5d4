"""MCAP recording, bag replay, offline analysis and plots of the SIL fault monitor."""

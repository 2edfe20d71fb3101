"""Tests of the network lab (common/netlab): impairment, schedule, relay, netem, netns, probe."""

"""The floor under every package: keys, messages, the action protocol, Zenoh helpers.

Like a ROS ``*_interfaces`` package it imports no other package of this project;
every component imports it.
"""

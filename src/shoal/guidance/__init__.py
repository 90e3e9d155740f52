"""The virtual leader's path and the formation offsets that give eta_d."""

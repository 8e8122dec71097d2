"""igen_cli/sim"""

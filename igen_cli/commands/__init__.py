"""igen_cli/commands"""

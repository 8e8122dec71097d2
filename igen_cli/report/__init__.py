"""igen_cli/report"""

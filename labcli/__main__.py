from labcli.cli.main import main

main()

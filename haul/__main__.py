from haul.app import main

main()
